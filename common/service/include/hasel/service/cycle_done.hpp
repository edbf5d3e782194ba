// Lockstep acknowledgements: a peer process answers tick k of the plant simulator with one
// CycleDone k once every actuator it serves is done with k (its output of tick k is written).
// No DDS entity here: the caller writes the message it is given.
#pragma once

#include <cstddef>
#include <cstdint>
#include <map>
#include <optional>
#include <string>

#include "hasel/dds/topics.hpp"

namespace hasel::service {

class CycleDoneTally {
 public:
  /// `instance`: the process's instance name (CycleDone.service); `actuator`: the one it serves
  /// (CycleDone.actuator_id) when `actuator_count` is 1, else ALL_ACTUATORS.
  CycleDoneTally(std::string instance, uint32_t actuator, size_t actuator_count);
  /// One actuator is done with `tick` (its sample time `sample_time_ns`): the CycleDone to
  /// publish when it completes the tick, else nothing.
  std::optional<msg::CycleDone> done(uint64_t tick, int64_t sample_time_ns);
  /// The CycleDone of a tick every actuator finished at once (seq counts on).
  msg::CycleDone all_done(uint64_t tick, int64_t sample_time_ns);
  /// Ticks with some but not all actuators done.
  size_t open_ticks() const { return count_.size(); }

 private:
  std::string instance_;
  uint32_t actuator_id_;
  size_t n_;
  std::map<uint64_t, size_t> count_;  // tick -> actuators done
  uint64_t seq_ = 0;
};

}  // namespace hasel::service
