#include "hasel/service/schedule.hpp"

namespace hasel::service {

int64_t PeriodicSchedule::tick(int64_t now, LatencyStats* stats) {
  const int64_t late = now - next_;
  if (stats) stats->add(late, period_);
  next_ += period_;
  if (now - next_ > 20 * period_) next_ = now + period_;
  return late;
}

}  // namespace hasel::service
