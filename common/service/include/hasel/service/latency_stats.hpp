// Statistics: latency samples (ns) and deadline misses.
//
// Percentiles come from a log-linear histogram (256 linear buckets per power of two, exact
// below 256 ns), so add() and p50()/p99() cost O(1) and O(buckets in use) whatever the run
// length: a service may publish them in its status every cycle. Resolution: a percentile is
// the midpoint of its bucket, within 0.2 % of the exact order statistic. max() is exact.
#pragma once

#include <cstddef>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <vector>

namespace hasel::service {

class LatencyStats {
 public:
  LatencyStats();
  /// Negative latencies count as 0. deadline_ns > 0: latency above it is a deadline miss.
  void add(int64_t latency_ns, int64_t deadline_ns = 0);
  void miss() { ++misses_; }
  uint64_t count() const { return n_; }
  uint64_t deadline_misses() const { return misses_; }
  int64_t percentile(double p) const;  ///< over every sample added
  int64_t p50() const { return percentile(0.5); }
  int64_t p99() const { return percentile(0.99); }
  int64_t max() const { return max_; }
  /// {"count":..,"deadline_misses":..,"p50_us":..,"p99_us":..,"max_us":..}
  nlohmann::json summary() const;

 private:
  static constexpr int kSubBits = 8;
  static size_t bucket_of(uint64_t v);
  static int64_t bucket_mid(size_t b);
  std::vector<uint64_t> hist_;
  size_t lo_ = SIZE_MAX, hi_ = 0;  ///< range of buckets in use
  uint64_t n_ = 0, misses_ = 0;
  int64_t max_ = 0;
};

}  // namespace hasel::service
