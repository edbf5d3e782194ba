#include "controller_node.hpp"

#include <algorithm>
#include <cmath>

namespace hasel::services {

ControllerServiceNode::ControllerServiceNode(const ControllerServiceConfig& cfg)
    : cfg_(cfg), ctl_(cfg.model, cfg.controller) {}

ControllerServiceNode::Output ControllerServiceNode::step(const msg::Measurement& m,
                                                          int64_t wall_ns) {
  const double gap_s = cfg_.resume_gap_periods * cfg_.controller.period_s;
  const double stall_s = std::max(static_cast<double>(m.sample_time_ns - last_ns_) * 1e-9,
                                  wall_ns != 0 && last_wall_ns_ != 0
                                      ? static_cast<double>(wall_ns - last_wall_ns_) * 1e-9
                                      : 0.0);
  const bool stalled = started_ && cfg_.resume_gap_periods > 0 && stall_s > gap_s;
  last_wall_ns_ = wall_ns;
  if (!started_) {
    started_ = true;
    t0_ns_ = m.sample_time_ns;
  }
  last_ns_ = m.sample_time_ns;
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
  // The reference in force: the latest one, or while it is lost the last stroke held still.
  const bool was_lost = ref_lost_;
  ref_lost_ = cfg_.reference_timeout_s > 0 &&
              static_cast<double>(m.sample_time_ns - ref_->sample_time_ns) * 1e-9 >
                  cfg_.reference_timeout_s;
  if (ref_lost_ && !was_lost) ++reference_losses_;
  msg::Reference ref = *ref_;
  if (ref_lost_) ref.dq_ref_mps = ref.ddq_ref_mps2 = 0.0;
  control::ControlInput in;
  in.t_s = static_cast<double>(m.sample_time_ns - t0_ns_) * 1e-9;
  in.q_m = m.q_est_m;
  in.p_kgmps = m.p_est_kgmps;
  in.Q_C = m.Q_est_C;
  in.ref.q_m = ref.q_ref_m;
  in.ref.dq_mps = ref.dq_ref_mps;
  in.ref.ddq_mps2 = ref.ddq_ref_mps2;
  auto start_resume = [&](double v_from, const Floor& floor) {
    const double d0 = m.q_est_m - ref.q_ref_m;
    resume_ = Resume{in.t_s, d0, std::max(0.05, 0.5 * M_PI * std::abs(d0) / cfg_.resume_rate_mps),
                     v_from, floor};
  };
  const double v_measured = std::isfinite(m.v_monitor_V) ? std::max(0.0, m.v_monitor_V) : 0.0;
  // First sample with a reference on a loaded actuator: start from the measured state.
  const bool first = !initialised_;
  initialised_ = true;
  // Or, started mid-run, off its reference: a controller restarted after the output fell to
  // 0 V finds the actuator at rest but the reference on a plateau; the law alone would see the
  // full error and saturate (measured: 0.18 mm overshoot of a 4 mm plateau). At the run's
  // start a reference away from rest (a step scenario) is the experiment: left alone.
  const bool loaded = std::isfinite(m.q_est_m) &&
                      (v_measured > kLoaded_V || m.q_est_m > cfg_.resume_reanchor_m ||
                       (mid_run_ && std::abs(m.q_est_m - ref.q_ref_m) > cfg_.resume_reanchor_m));
  if (first && cfg_.bumpless_start && loaded) {
    bumpless_ = true;
    start_resume(v_measured, Floor{});
    last_cmd_V_ = v_measured;
  }
  // References back after a loss: re-approach the (possibly distant) new one.
  const bool ref_back = was_lost && !ref_lost_;
  if (ref_back && std::isfinite(m.q_est_m)) {
    start_resume(last_cmd_V_, Floor{});
    ++resumes_;
  }
  // The amplifier not applying the commands (its watchdog ramped it down, an e-stop, not yet
  // active): the monitor far below the last command for resume_outage_periods samples in a row.
  const bool amp_out = cfg_.resume_outage_periods > 0 && std::isfinite(m.v_monitor_V) &&
                       last_cmd_V_ > kOutageMinCommand_V && v_measured < 0.5 * last_cmd_V_;
  amp_out_samples_ = amp_out ? amp_out_samples_ + 1 : 0;
  const bool outage =
      amp_out_samples_ > 0 && static_cast<double>(amp_out_samples_) >= cfg_.resume_outage_periods;
  if (outage) {
    amp_out_samples_ = 0;
    ++outages_;
  }
  if ((stalled || outage) && std::isfinite(m.q_est_m)) {
    // The floor only after a stall, from a reading at most kFloorMaxAge_s old (in sample
    // time and, in real time, on this process's clock), never above the voltage that holds
    // the reference statically, and not when the references have just come back (they may be
    // elsewhere on the trajectory). Any doubt starts from the measured voltage: an outage (a
    // tripped watchdog while this process ran, an e-stop), a long stall or a run of stalls.
    Floor floor;
    const int64_t max_age = static_cast<int64_t>(kFloorMaxAge_s * 1e9);
    const bool fresh =
        following_.sample_ns != 0 && m.sample_time_ns - following_.sample_ns <= max_age &&
        (wall_ns == 0 || following_.wall_ns == 0 || wall_ns - following_.wall_ns <= max_age);
    if (stalled && !outage && !ref_back && fresh) {
      double Q_star = 0, v_star = 0;
      ctl_.equilibrium(in.ref, &Q_star, &v_star);
      floor.v_V = std::min(following_.v_V, v_star);
      floor.until_ns = following_.sample_ns + max_age;
      floor.until_wall_ns = following_.wall_ns == 0 ? 0 : following_.wall_ns + max_age;
    }
    start_resume(v_measured, floor);
    ++resumes_;
  } else if (resume_ && std::isfinite(m.q_est_m)) {
    // Restart only from a stroke outside the band [where it began, where it is now] (a lag
    // inside it keeps the re-approach: see the header), or off the reference at its end.
    const double u = std::min(1.0, (in.t_s - resume_->t0_s) / resume_->duration_s);
    const double d0 = resume_->offset_m, d_r = d0 * 0.5 * (1.0 + std::cos(M_PI * u));
    const double e = m.q_est_m - ref.q_ref_m, tol = cfg_.resume_reanchor_m;
    const bool outside =
        u < 1.0 ? e < std::min(d0, d_r) - tol || e > std::max(d0, d_r) + tol : std::abs(e) > tol;
    if (outside) start_resume(std::min(resume_->v_last_V, v_measured), resume_->floor);
  }
  if (resume_) {
    const double u = (in.t_s - resume_->t0_s) / resume_->duration_s;
    if (u >= 1.0) {
      resume_.reset();
    } else {
      // Raised-cosine blend: no jump in the reference's velocity at either end.
      const double T = resume_->duration_s, d0 = resume_->offset_m;
      in.ref.q_m += d0 * 0.5 * (1.0 + std::cos(M_PI * u));
      in.ref.dq_mps -= d0 * 0.5 * M_PI / T * std::sin(M_PI * u);
      in.ref.ddq_mps2 -= d0 * 0.5 * M_PI * M_PI / (T * T) * std::cos(M_PI * u);
    }
  }
  const double L = cfg_.controller.feedforward_lead_s;
  in.ref_lead = in.ref;
  in.ref_lead.q_m += ref.dq_ref_mps * L + 0.5 * ref.ddq_ref_mps2 * L * L;
  in.ref_lead.dq_mps += ref.ddq_ref_mps2 * L;
  // The integral carries the present output only when there is one: at rest (a restart after
  // the output fell to 0 V) it starts empty. Measured: set from a discharged actuator, whose
  // estimates swing by millimetres around the contact, it came out at 0.25 C and held the
  // command at 10 kV for 1.2 s (a 5.5 mm overshoot).
  if (first && bumpless_ && v_measured > kLoaded_V) ctl_.initialise_output(in, v_measured);
  const control::ControlOutput out = ctl_.step(in);
  c.v_cmd_V = out.v_cmd_V;
  if (resume_) {
    const Floor& f = resume_->floor;
    const bool floor_on = m.sample_time_ns <= f.until_ns &&
                          (wall_ns == 0 || f.until_wall_ns == 0 || wall_ns <= f.until_wall_ns);
    c.v_cmd_V = std::min(c.v_cmd_V, std::max(floor_on ? f.v_V : 0.0,
                                             resume_->v_last_V + cfg_.resume_slew_V_per_s *
                                                                     cfg_.controller.period_s));
    resume_->v_last_V = c.v_cmd_V;
  }
  if (!amp_out && !stalled) following_ = Following{v_measured, m.sample_time_ns, wall_ns};
  last_cmd_V_ = c.v_cmd_V;
  st.mode = out.input_fault ? hasel_CONTROLLER_FAULT
            : ref_lost_     ? hasel_CONTROLLER_HOLD
                            : hasel_CONTROLLER_CLOSED_LOOP;
  st.integral_state = out.x_c_C;
  st.error_m = m.q_est_m - ref.q_ref_m;
  st.saturated = out.saturated;
  return o;
}

}  // namespace hasel::services
