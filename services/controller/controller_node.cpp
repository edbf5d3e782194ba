#include "controller_node.hpp"

#include <cmath>

namespace hasel::services {

ControllerServiceNode::ControllerServiceNode(const ControllerServiceConfig& cfg)
    : cfg_(cfg), ctl_(cfg.model, cfg.controller) {}

ControllerServiceNode::Output ControllerServiceNode::step(const msg::Measurement& m) {
  if (!started_) {
    started_ = true;
    t0_ns_ = m.sample_time_ns;
  }
  Output o{};
  msg::VoltageCommand& c = o.command;
  msg::ControllerStatus& st = o.status;
  c.seq = st.seq = seq_++;
  c.sample_time_ns = st.sample_time_ns = m.sample_time_ns;
  c.source_time_ns = st.source_time_ns = m.source_time_ns;
  c.actuator_id = st.actuator_id = m.actuator_id;
  if (!ref_) {
    c.v_cmd_V = 0.0;
    st.mode = hasel_CONTROLLER_HOLD;
    return o;
  }
  control::ControlInput in;
  in.t_s = static_cast<double>(m.sample_time_ns - t0_ns_) * 1e-9;
  in.q_m = m.q_est_m;
  in.p_kgmps = m.p_est_kgmps;
  in.Q_C = m.Q_est_C;
  in.ref.q_m = ref_->q_ref_m;
  in.ref.dq_mps = ref_->dq_ref_mps;
  in.ref.ddq_mps2 = ref_->ddq_ref_mps2;
  const double L = cfg_.controller.feedforward_lead_s;
  in.ref_lead = in.ref;
  in.ref_lead.q_m += ref_->dq_ref_mps * L + 0.5 * ref_->ddq_ref_mps2 * L * L;
  in.ref_lead.dq_mps += ref_->ddq_ref_mps2 * L;
  const control::ControlOutput out = ctl_.step(in);
  c.v_cmd_V = out.v_cmd_V;
  st.mode = out.input_fault ? hasel_CONTROLLER_FAULT : hasel_CONTROLLER_CLOSED_LOOP;
  st.integral_state = out.x_c_C;
  st.error_m = m.q_est_m - ref_->q_ref_m;
  st.saturated = out.saturated;
  return o;
}

}  // namespace hasel::services
