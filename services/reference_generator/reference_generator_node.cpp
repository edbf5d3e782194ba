#include "reference_generator_node.hpp"

#include <algorithm>

namespace hasel::services {

msg::Reference ReferenceGeneratorNode::step(double t_s, int64_t sample_time_ns,
                                            int64_t source_time_ns) {
  const double d = traj_.duration_s();
  const bool past_end = t_s > d;
  const control::RefSample r = traj_(std::clamp(t_s, 0.0, d));
  msg::Reference out{};
  out.seq = seq_++;
  out.sample_time_ns = sample_time_ns;
  out.source_time_ns = source_time_ns;
  out.actuator_id = actuator_;
  out.q_ref_m = r.q_m;
  out.dq_ref_mps = past_end ? 0.0 : r.dq_mps;
  out.ddq_ref_mps2 = past_end ? 0.0 : r.ddq_mps2;
  return out;
}

}  // namespace hasel::services
