#include "hasel/recording/loss.hpp"

#include <cstdio>
#include <iterator>

namespace hasel::recording {

uint64_t LossCounter::observe(const std::string& topic, int64_t writer, const std::string& key,
                              uint64_t seq) {
  ++received_;
  auto [it, fresh] = streams_.try_emplace({topic, key, writer});
  StreamStats& s = it->second.stats;
  auto& missing = it->second.missing;
  ++s.received;
  if (fresh) {
    s.topic = topic;
    s.writer = writer;
    s.key = key;
    s.first_seq = s.last_seq = seq;
    return 0;
  }
  if (seq > s.last_seq) {
    const uint64_t gap = seq - s.last_seq - 1;
    if (gap > 0) {
      missing.emplace(s.last_seq + 1, seq - 1);
      if (missing.size() > kLateWindow) missing.erase(missing.begin());
      s.lost += gap;
      ++s.gaps;
      lost_ += gap;
    }
    s.last_seq = seq;
    return gap;
  }
  // Out of order: a seq inside a remembered gap, or just below the start of the stream.
  auto g = missing.upper_bound(seq);
  if (g != missing.begin() && std::prev(g)->second >= seq) {
    --g;
    const uint64_t a = g->first, b = g->second;
    missing.erase(g);
    if (a < seq) missing.emplace(a, seq - 1);
    if (seq < b) missing.emplace(seq + 1, b);
    --s.lost;
    --lost_;
    ++s.late;
    return 0;
  }
  if (seq < s.first_seq && s.last_seq - seq <= kEarlyWindow && s.restarts == 0) {
    // The samples between it and the old start are lost until they arrive too.
    const uint64_t gap = s.first_seq - seq - 1;
    if (gap > 0) {
      missing.emplace(seq + 1, s.first_seq - 1);
      s.lost += gap;
      ++s.gaps;
      lost_ += gap;
    }
    s.first_seq = seq;
    ++s.late;
    return gap;
  }
  if (seq == 0) {  // the writer started over (same identity): new baseline
    ++s.restarts;
    s.last_seq = 0;
    missing.clear();
  } else {
    ++s.duplicates;
  }
  return 0;
}

uint64_t LossCounter::total_head() const {
  uint64_t n = 0;
  for (const auto& [k, s] : streams_) n += s.stats.head();
  return n;
}

std::vector<StreamStats> LossCounter::streams() const {
  std::vector<StreamStats> out;
  out.reserve(streams_.size());
  for (const auto& [k, s] : streams_) out.push_back(s.stats);
  return out;
}

std::string LossCounter::report(bool all) const {
  std::string out;
  char line[512];
  std::snprintf(line, sizeof line, "%-30s %-28s %12s %10s %8s %6s %6s %6s %10s\n", "topic",
                "instance", "received", "lost", "gaps", "dups", "rest.", "late", "head");
  out += line;
  for (const auto& [k, stream] : streams_) {
    const StreamStats& s = stream.stats;
    if (!all && s.lost == 0 && s.duplicates == 0 && s.restarts == 0 && s.late == 0 &&
        s.head() == 0) {
      continue;
    }
    std::snprintf(
        line, sizeof line, "%-30s %-28s %12llu %10llu %8llu %6llu %6llu %6llu %10llu\n",
        s.topic.c_str(), s.key.empty() ? "-" : s.key.c_str(),
        static_cast<unsigned long long>(s.received), static_cast<unsigned long long>(s.lost),
        static_cast<unsigned long long>(s.gaps), static_cast<unsigned long long>(s.duplicates),
        static_cast<unsigned long long>(s.restarts), static_cast<unsigned long long>(s.late),
        static_cast<unsigned long long>(s.head()));
    out += line;
  }
  const uint64_t head = total_head();
  std::snprintf(line, sizeof line,
                "total: %llu received, %llu lost (%.4f %%) in %zu streams, %llu before the first "
                "sample of a stream (head)\n",
                static_cast<unsigned long long>(received_), static_cast<unsigned long long>(lost_),
                received_ + lost_ ? 100.0 * lost_ / double(received_ + lost_) : 0.0,
                streams_.size(), static_cast<unsigned long long>(head));
  out += line;
  return out;
}

}  // namespace hasel::recording
