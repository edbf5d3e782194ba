#include "hasel/recording/loss.hpp"

#include <cstdio>

namespace hasel::recording {

uint64_t LossCounter::observe(const std::string& topic, int64_t writer, const std::string& key,
                              uint64_t seq) {
  ++received_;
  auto [it, fresh] = streams_.try_emplace({topic, key, writer});
  StreamStats& s = it->second;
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
    s.last_seq = seq;
    if (gap > 0) {
      s.lost += gap;
      ++s.gaps;
      lost_ += gap;
    }
    return gap;
  }
  if (seq == 0) {  // the writer started over (same identity): new baseline
    ++s.restarts;
    s.last_seq = 0;
  } else {
    ++s.duplicates;
  }
  return 0;
}

std::vector<StreamStats> LossCounter::streams() const {
  std::vector<StreamStats> out;
  out.reserve(streams_.size());
  for (const auto& [k, s] : streams_) out.push_back(s);
  return out;
}

std::string LossCounter::report(bool all) const {
  std::string out;
  char line[512];
  std::snprintf(line, sizeof line, "%-30s %-28s %12s %10s %8s %6s %6s\n", "topic", "instance",
                "received", "lost", "gaps", "dups", "rest.");
  out += line;
  for (const auto& [k, s] : streams_) {
    if (!all && s.lost == 0 && s.duplicates == 0 && s.restarts == 0) continue;
    std::snprintf(line, sizeof line, "%-30s %-28s %12llu %10llu %8llu %6llu %6llu\n",
                  s.topic.c_str(), s.key.empty() ? "-" : s.key.c_str(),
                  static_cast<unsigned long long>(s.received),
                  static_cast<unsigned long long>(s.lost), static_cast<unsigned long long>(s.gaps),
                  static_cast<unsigned long long>(s.duplicates),
                  static_cast<unsigned long long>(s.restarts));
    out += line;
  }
  std::snprintf(line, sizeof line, "total: %llu received, %llu lost (%.4f %%) in %zu streams\n",
                static_cast<unsigned long long>(received_), static_cast<unsigned long long>(lost_),
                received_ + lost_ ? 100.0 * lost_ / double(received_ + lost_) : 0.0,
                streams_.size());
  out += line;
  return out;
}

}  // namespace hasel::recording
