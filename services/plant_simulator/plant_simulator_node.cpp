#include "plant_simulator_node.hpp"

#include <algorithm>
#include <cmath>

namespace hasel::services {

namespace {
sim::SimOptions options(const control::PlantConfig& p, sim::Integrator integrator) {
  sim::SimOptions o = sim::plant_tick_options(integrator, p.effects.any());
  o.rtol = p.rtol;  // CVODE's
  return o;
}
}  // namespace

PlantSimulatorNode::PlantSimulatorNode(const PlantSimulatorConfig& cfg)
    : cfg_(cfg),
      sim_(control::scaled_plant_params(cfg.plant), cfg.plant.effects,
           cfg.plant.load_mass_kg * cfg.plant.mass_scale, options(cfg.plant, cfg.integrator)),
      sensors_(cfg.sensors),
      amp_(cfg.amplifier),
      loads_(cfg.plant.load_changes) {
  std::stable_sort(
      loads_.begin(), loads_.end(),
      [](const sim::LoadChange& a, const sim::LoadChange& b) { return a.t_s < b.t_s; });
  sim_.reset({std::max(cfg.start_m, 0.0), 0.0, 0.0}, 0.0);
}

void PlantSimulatorNode::on_dac(const msg::DacCommand& d) {
  if (d.actuator_id != cfg_.actuator_id) return;
  dac_V_ = std::isfinite(d.dac_V) ? std::clamp(d.dac_V, 0.0, 10.0) : 0.0;
  dac_src_ns_ = d.source_time_ns;
  fresh_dac_ = true;
}

void PlantSimulatorNode::add_load_change(double t_s, double mass_kg) {
  sim::LoadChange c{t_s, mass_kg};
  auto it = std::upper_bound(
      loads_.begin() + static_cast<std::ptrdiff_t>(next_load_), loads_.end(), c,
      [](const sim::LoadChange& a, const sim::LoadChange& b) { return a.t_s < b.t_s; });
  loads_.insert(it, c);
}

double PlantSimulatorNode::adc(double v) const {
  if (!std::isfinite(v)) return cfg_.adc_range_V;
  const double lsb = 2.0 * cfg_.adc_range_V / std::ldexp(1.0, cfg_.adc_bits);
  const double q = lsb * std::round(v / lsb);
  return std::clamp(q, -cfg_.adc_range_V, cfg_.adc_range_V - lsb);
}

PlantSimulatorNode::Output PlantSimulatorNode::step(uint64_t tick, int64_t stamp_ns) {
  const double T = static_cast<double>(cfg_.period_ns) * 1e-9;
  const double tk = static_cast<double>(tick) * T;
  Output o{};
  if (fresh_dac_) {
    fresh_dac_ = false;
    have_dac_ = true;
    dac_expired_ = false;
    dac_tick_ = tick;
  } else if (have_dac_ && cfg_.dac_deadline_periods > 0 &&
             tick >= dac_tick_ + static_cast<uint64_t>(cfg_.dac_deadline_periods)) {
    dac_V_ = 0.0;  // the DAC's deadline: the last command has expired
    if (!dac_expired_) ++dac_trips_;
    dac_expired_ = true;
  }
  if (started_) {
    // The command latched during the last period acts over [t_prev, t_k].
    const double C_load = sim_.model().capacitance(std::max(q_prev_, 0.0));
    sim_.set_input(amp_.drive(t_prev_, tk - t_prev_, dac_V_ * cfg_.amplifier.gain_V_per_V, C_load));
  }
  while (next_load_ < loads_.size() && loads_[next_load_].t_s <= tk) {
    const auto& l = loads_[next_load_];
    sim_.advance_to(std::max(sim_.time(), l.t_s));
    const double before = sim_.load_mass();
    sim_.set_load_mass(l.mass_kg * cfg_.plant.mass_scale);
    msg::LoadEvent e{};
    e.seq = load_seq_++;
    e.sample_time_ns = stamp_ns;
    e.source_time_ns = stamp_ns;
    e.actuator_id = cfg_.actuator_id;
    e.apply_time_ns = static_cast<int64_t>(std::llround(l.t_s * 1e9));
    e.new_mass_kg = sim_.load_mass();
    e.delta_mass_kg = e.new_mass_kg - before;
    o.load_events.push_back(e);
    ++next_load_;
  }
  sim_.advance_to(std::max(sim_.time(), tk));
  const model::State x = sim_.state();
  control::SensorTruth truth;
  truth.t_s = tk;
  truth.q_m = x.q;
  truth.v_out_V = amp_.output();
  // Mean terminal current over the period (the charge delivered: with leakage or retention not
  // all of it stays on the electrodes); the laser sees the stroke through its delay, if any.
  const sim::SimPoint now = sim_.sample();
  const double Qd = sim_.delivered_charge();
  truth.i_avg_A = started_ ? (Qd - Q_prev_) / T : 0.0;
  truth.q_m = now.q_meas_m;
  const control::SensorSample s = sensors_.acquire(truth);
  Q_prev_ = Qd;
  q_prev_ = x.q;
  t_prev_ = tk;
  started_ = true;

  const Calibration& hw = cfg_.hardware;
  msg::AdcFrame& f = o.adc;
  f.seq = seq_;
  f.sample_time_ns = f.source_time_ns = stamp_ns;
  f.actuator_id = cfg_.actuator_id;
  f.tick = tick;
  f.laser_V = adc(s.q_m / hw.laser_m_per_V + hw.laser_offset_V);
  for (const auto& d : cfg_.laser_dropouts) {
    if (tk >= d.t_s && tk < d.t_s + d.duration_s) f.laser_V = adc(cfg_.adc_range_V);
  }
  f.current_monitor_V = adc(s.i_A / hw.current_A_per_V + hw.current_offset_V);
  f.voltage_monitor_V = adc(s.v_monitor_V / hw.voltage_V_per_V + hw.voltage_offset_V);

  msg::SimTruth& t = o.truth;
  t.seq = seq_++;
  t.sample_time_ns = stamp_ns;
  t.source_time_ns = dac_src_ns_ ? dac_src_ns_ : stamp_ns;
  t.actuator_id = cfg_.actuator_id;
  t.q_m = x.q;
  t.p_kgmps = x.p;
  t.Q_C = x.Q;
  t.v_applied_V = amp_.output();
  t.i_A = now.i_A;
  t.H_J = now.H_J;
  t.load_mass_kg = sim_.load_mass();
  return o;
}

}  // namespace hasel::services
