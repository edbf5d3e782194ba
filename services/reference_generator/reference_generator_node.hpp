// Reference generator node (no DDS): the scenario's trajectory q*(t) sampled at the time it is
// given. Trigger: a ClockTick (lockstep) or its own timer (realtime). Output: Reference.
#pragma once

#include <cstdint>

#include "hasel/control/reference.hpp"
#include "hasel/dds/topics.hpp"

namespace hasel::services {

class ReferenceGeneratorNode {
 public:
  ReferenceGeneratorNode(control::Trajectory trajectory, uint32_t actuator_id)
      : traj_(std::move(trajectory)), actuator_(actuator_id) {}

  /// The reference at trajectory time t_s (past the end: the last value, zero rates).
  msg::Reference step(double t_s, int64_t sample_time_ns, int64_t source_time_ns);

  double duration_s() const { return traj_.duration_s(); }
  uint64_t published() const { return seq_; }

 private:
  control::Trajectory traj_;
  uint32_t actuator_;
  uint64_t seq_ = 0;
};

}  // namespace hasel::services
