#include "hasel/service/latency_stats.hpp"

#include <algorithm>

namespace hasel::service {

using nlohmann::json;

LatencyStats::LatencyStats() : hist_((64 - kSubBits + 1) << kSubBits, 0) {}

size_t LatencyStats::bucket_of(uint64_t v) {
  constexpr uint64_t kSub = uint64_t{1} << kSubBits;
  if (v < kSub) return static_cast<size_t>(v);
  const int e = 63 - __builtin_clzll(v);  // floor(log2 v) >= kSubBits
  const uint64_t sub = (v >> (e - kSubBits)) - kSub;
  return static_cast<size_t>((static_cast<uint64_t>(e - kSubBits + 1) << kSubBits) + sub);
}

int64_t LatencyStats::bucket_mid(size_t b) {
  constexpr size_t kSub = size_t{1} << kSubBits;
  if (b < kSub) return static_cast<int64_t>(b);
  const int shift = static_cast<int>(b >> kSubBits) - 1;  // e - kSubBits
  const uint64_t lower = (kSub + (b & (kSub - 1))) << shift;
  return static_cast<int64_t>(lower + ((uint64_t{1} << shift) >> 1));
}

void LatencyStats::add(int64_t latency_ns, int64_t deadline_ns) {
  const size_t b = bucket_of(static_cast<uint64_t>(std::max<int64_t>(latency_ns, 0)));
  ++hist_[b];
  lo_ = std::min(lo_, b);
  hi_ = std::max(hi_, b);
  max_ = n_ == 0 ? latency_ns : std::max(max_, latency_ns);
  ++n_;
  if (deadline_ns > 0 && latency_ns > deadline_ns) ++misses_;
}

int64_t LatencyStats::percentile(double p) const {
  if (n_ == 0) return 0;
  // Rank of the order statistic (0-based), as std::nth_element would pick it.
  const auto k = static_cast<uint64_t>(std::clamp(p, 0.0, 1.0) * static_cast<double>(n_ - 1));
  uint64_t seen = 0;
  for (size_t b = lo_; b <= hi_; ++b) {
    seen += hist_[b];
    if (seen > k) return std::min(bucket_mid(b), max_);
  }
  return max_;
}

json LatencyStats::summary() const {
  return {{"count", n_},
          {"deadline_misses", misses_},
          {"p50_us", static_cast<double>(p50()) / 1e3},
          {"p99_us", static_cast<double>(p99()) / 1e3},
          {"max_us", static_cast<double>(max_) / 1e3}};
}

}  // namespace hasel::service
