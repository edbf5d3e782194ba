#include "hasel/control/nodes.hpp"

#include <algorithm>
#include <cmath>

namespace hasel::control {

double SensorAcquisition::measure(double x, double sigma, double quant) {
  double y = x + (sigma > 0 ? sigma * n01_(rng_) : 0.0);
  if (quant > 0) y = quant * std::round(y / quant);
  return y;
}

SensorSample SensorAcquisition::acquire(const SensorTruth& t) {
  SensorSample s;
  s.t_s = t.t_s;
  s.q_m = measure(t.q_m, cfg_.q_noise_m, cfg_.q_quant_m);
  s.i_A = measure(t.i_avg_A + cfg_.i_offset_A, cfg_.i_noise_A, cfg_.i_quant_A);
  s.v_monitor_V = measure(t.v_out_V, cfg_.v_noise_V, cfg_.v_quant_V);
  return s;
}

ControllerNode::ControllerNode(const model::ModelParams& params, ControllerConfig ctl,
                               EstimatorConfig est, Trajectory reference, double amplifier_gain)
    : ctl_(params, ctl),
      est_cfg_(est),
      kf_(params, ctl.nominal_mass_kg, est.kalman),
      diff_(est.differentiator_Hz),
      charge_(params, est.charge, est.charge_correction_Hz),
      ref_(std::move(reference)),
      gain_(amplifier_gain) {}

void ControllerNode::reset(double t0_s, double q0_m) {
  ctl_.reset();
  kf_.reset(q0_m, t0_s);
  diff_.reset(q0_m, t0_s);
  charge_.reset(0.0, t0_s);
  Q_drive_ = 0;
}

Command ControllerNode::step(const SensorSample& s) {
  Command c;
  c.t_s = s.t_s;
  charge_.update(s.t_s, s.q_m, s.i_A, s.v_monitor_V);
  double q = s.q_m, v = 0;
  if (est_cfg_.momentum == MomentumMode::kKalman) {
    kf_.update(s.t_s, s.q_m, Q_drive_);
    q = kf_.q();
    v = kf_.velocity();
  } else {
    diff_.update(s.t_s, s.q_m);
    q = diff_.q();
    v = diff_.velocity();
  }
  const double m = ctl_.config().nominal_mass_kg;
  ControlInput in;
  in.t_s = s.t_s;
  // The position in (23) is the measurement filtered by the estimator: the laser is the truth
  // the paper regulates, the filter only removes noise the controller would amplify by a1 r kp.
  in.q_m = q;
  in.p_kgmps = m * v;
  in.Q_C = charge_.charge();
  in.ref = ref_(s.t_s);
  in.ref_lead = ref_(s.t_s + ctl_.config().feedforward_lead_s);
  c.ctl = ctl_.step(in);
  c.v_cmd_V = c.ctl.v_cmd_V;
  c.dac_V = c.v_cmd_V / gain_;
  c.q_est_m = q;
  c.p_est_kgmps = in.p_kgmps;
  c.Q_est_C = in.Q_C;
  c.ref = in.ref;
  const double qc =
      std::clamp(std::isfinite(q) ? q : 0.0, 0.0, 0.98 * ctl_.model().full_zip_stroke());
  Q_drive_ = ctl_.model().capacitance(qc) * c.v_cmd_V;
  return c;
}

}  // namespace hasel::control
