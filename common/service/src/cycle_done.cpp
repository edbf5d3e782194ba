#include "hasel/service/cycle_done.hpp"

#include <utility>

#include "hasel/dds/strings.hpp"

namespace hasel::service {

CycleDoneTally::CycleDoneTally(std::string instance, uint32_t actuator, size_t actuator_count)
    : instance_(std::move(instance)),
      actuator_id_(actuator_count == 1 ? actuator : hasel_ALL_ACTUATORS),
      n_(actuator_count) {}

std::optional<msg::CycleDone> CycleDoneTally::done(uint64_t tick, int64_t sample_time_ns) {
  if (++count_[tick] != n_) return std::nullopt;
  count_.erase(tick);
  return all_done(tick, sample_time_ns);
}

msg::CycleDone CycleDoneTally::all_done(uint64_t tick, int64_t sample_time_ns) {
  msg::CycleDone d{};
  d.seq = seq_++;
  d.sample_time_ns = d.source_time_ns = sample_time_ns;
  dds::set_string(d.service, instance_);
  d.actuator_id = actuator_id_;
  d.tick = tick;
  return d;
}

}  // namespace hasel::service
