#include "sensor_acquisition_node.hpp"

#include <algorithm>
#include <cmath>

namespace hasel::services {

SensorAcquisitionNode::SensorAcquisitionNode(const SensorAcquisitionConfig& cfg)
    : cfg_(cfg),
      model_(cfg.model, cfg.nominal_mass_kg),
      kf_(cfg.model, cfg.nominal_mass_kg, cfg.estimator.kalman),
      diff_(cfg.estimator.differentiator_Hz),
      charge_(cfg.model, cfg.estimator.charge, cfg.estimator.charge_correction_Hz) {}

void SensorAcquisitionNode::on_command(const msg::VoltageCommand& c) {
  last_cmd_t_ = c.sample_time_ns;
  const double qc =
      std::clamp(std::isfinite(q_est_) ? q_est_ : 0.0, 0.0, 0.98 * model_.full_zip_stroke());
  Q_drive_ = std::isfinite(c.v_cmd_V) ? model_.capacitance(qc) * c.v_cmd_V : Q_drive_;
}

msg::Measurement SensorAcquisitionNode::step(const msg::AdcFrame& f) {
  const Calibration& cal = cfg_.calibration;
  const Detection& det = cfg_.detection;
  if (!started_) {
    started_ = true;
    t0_ns_ = f.sample_time_ns;
    kf_.reset(cfg_.start_m, 0.0);
    diff_.reset(cfg_.start_m, 0.0);
    charge_.reset(0.0, 0.0);
    q_good_ = q_est_ = cfg_.start_m;
  }
  const double t = static_cast<double>(f.sample_time_ns - t0_ns_) * 1e-9;
  msg::Measurement m{};
  m.seq = seq_++;
  m.sample_time_ns = f.sample_time_ns;
  m.source_time_ns = f.sample_time_ns;
  m.actuator_id = f.actuator_id;
  m.q_m = cal.laser_m_per_V * (f.laser_V - cal.laser_offset_V);
  m.i_A = cal.current_A_per_V * (f.current_monitor_V - cal.current_offset_V);
  m.v_monitor_V = cal.voltage_V_per_V * (f.voltage_monitor_V - cal.voltage_offset_V);
  uint32_t flags = 0;
  if (!std::isfinite(f.laser_V) || f.laser_V < det.laser_min_V || f.laser_V > det.laser_max_V) {
    flags |= hasel_MEAS_FLAG_DROPOUT;
  } else if (std::fabs(m.q_m - q_good_) > det.outlier_jump_m &&
             ++outlier_run_ <= det.outlier_accept_after) {
    flags |= hasel_MEAS_FLAG_OUTLIER;
  }
  if (!(flags & hasel_MEAS_FLAG_OUTLIER)) outlier_run_ = 0;
  if (!std::isfinite(f.current_monitor_V) || !std::isfinite(f.voltage_monitor_V) ||
      std::fabs(f.current_monitor_V) >= det.adc_rail_V ||
      std::fabs(f.voltage_monitor_V) >= det.adc_rail_V) {
    flags |= hasel_MEAS_FLAG_SATURATED;
    ++saturations_;
  }
  if (flags & hasel_MEAS_FLAG_DROPOUT) ++dropouts_;
  if (flags & hasel_MEAS_FLAG_OUTLIER) ++outliers_;
  if (!(flags & (hasel_MEAS_FLAG_DROPOUT | hasel_MEAS_FLAG_OUTLIER))) q_good_ = m.q_m;
  const double q_in = q_good_;  // held on a bad sample
  const double i_in = std::isfinite(m.i_A) ? m.i_A : 0.0;
  const double v_in = std::isfinite(m.v_monitor_V) ? m.v_monitor_V : 0.0;
  charge_.update(t, q_in, i_in, v_in);
  double q = q_in, v = 0;
  if (cfg_.estimator.momentum == control::MomentumMode::kKalman) {
    kf_.update(t, q_in, Q_drive_);
    q = kf_.q();
    v = kf_.velocity();
  } else {
    diff_.update(t, q_in);
    q = diff_.q();
    v = diff_.velocity();
  }
  q_est_ = q;
  m.q_est_m = q;
  m.p_est_kgmps = cfg_.nominal_mass_kg * v;
  m.Q_est_C = charge_.charge();
  m.flags = flags;
  return m;
}

}  // namespace hasel::services
