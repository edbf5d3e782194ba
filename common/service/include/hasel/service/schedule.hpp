// The periodic schedule of realtime loops and the tick of a lockstep sample time.
#pragma once

#include <cstdint>

#include "hasel/service/latency_stats.hpp"

namespace hasel::service {

/// Fixed-rate schedule on the monotonic clock: absolute deadlines t0 + k T; a tick that starts
/// more than one period late counts as a deadline miss; more than 20 periods behind, the
/// schedule is re-based (no burst of catch-up ticks).
class PeriodicSchedule {
 public:
  explicit PeriodicSchedule(int64_t period_ns) : period_(period_ns) {}
  void start(int64_t now_mono_ns) { next_ = now_mono_ns; }
  int64_t next_deadline() const { return next_; }
  /// Call when now >= next_deadline(): returns the lateness and advances.
  int64_t tick(int64_t now_mono_ns, LatencyStats* stats);

 private:
  int64_t period_;
  int64_t next_ = 0;
};

/// The tick of a lockstep sample time (times are tick * period).
inline uint64_t tick_of(int64_t sample_time_ns, int64_t period_ns) {
  return static_cast<uint64_t>((sample_time_ns + period_ns / 2) / period_ns);
}

}  // namespace hasel::service
