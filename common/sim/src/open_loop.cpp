#include "hasel/sim/open_loop.hpp"

#include <algorithm>
#include <cmath>

namespace hasel::sim {

io::Experiment to_experiment(const std::vector<SimPoint>& pts) {
  io::Experiment e;
  std::vector<double> t, v, q, i, p, Q, H, c, qt;
  bool delayed = false;  // sensor_delay: q_m is what the sensor reports, q_true_m the stroke
  for (const auto& s : pts) {
    t.push_back(s.t_s);
    v.push_back(s.v_V);
    q.push_back(s.q_meas_m);
    qt.push_back(s.q_m);
    delayed = delayed || s.q_meas_m != s.q_m;
    i.push_back(s.i_A);
    p.push_back(s.p_kgmps);
    Q.push_back(s.Q_C);
    H.push_back(s.H_J);
    c.push_back(static_cast<double>(s.contact));
  }
  e.set_column("t_s", std::move(t));
  e.set_column("v_V", std::move(v));
  e.set_column("q_m", std::move(q));
  e.set_column("i_A", std::move(i));
  e.set_column("p_kgmps", std::move(p));
  e.set_column("Q_C", std::move(Q));
  e.set_column("H_J", std::move(H));
  e.set_column("contact", std::move(c));
  if (delayed) e.set_column("q_true_m", std::move(qt));
  return e;
}

StepResponseMetrics step_metrics(const std::vector<SimPoint>& pts, double t_on_s, double t_end_s) {
  StepResponseMetrics m;
  std::vector<const SimPoint*> w;
  for (const auto& s : pts)
    if (s.t_s >= t_on_s && s.t_s <= t_end_s) w.push_back(&s);
  if (w.empty()) return m;
  const double q0 = w.front()->q_m;
  m.final_m = w.back()->q_m;
  const double span = m.final_m - q0;
  double t10 = NAN, t90 = NAN, qmax = q0;
  for (const auto* s : w) {
    if (std::isnan(t10) && s->q_m - q0 >= 0.1 * span) t10 = s->t_s;
    if (std::isnan(t90) && s->q_m - q0 >= 0.9 * span) t90 = s->t_s;
    qmax = std::max(qmax, s->q_m);
  }
  m.rise_time_s = t90 - t10;
  m.overshoot = span != 0 ? (qmax - m.final_m) / span : 0.0;
  return m;
}

OpenLoopSummary run_open_loop_demo(const model::ModelParams& params, const OpenLoopDemo& d,
                                   const SimOptions& options) {
  OpenLoopSummary s;
  const double t_step_end = d.t_on_s + d.step_hold_s;
  s.input = step_input(d.step_V, d.t_on_s, t_step_end);
  // The sine starts at its offset's phase that continues from the step level smoothly enough:
  // a jump to the sine's start value is fine (the simulator restarts at jumps).
  PiecewiseLinear sine =
      sine_input(d.sine_offset_V, d.sine_amplitude_V, d.sine_frequency_Hz, d.sine_duration_s);
  s.input.append_shifted(sine);
  const double duration = s.input.end_time();
  s.points = simulate(params, d.mass_kg, s.input, duration, d.rate_Hz, {}, options, &s.energy);
  s.step = step_metrics(s.points, d.t_on_s, t_step_end);
  for (const auto& p : s.points) {
    s.peak_current_A = std::max(s.peak_current_A, std::abs(p.i_A));
  }
  s.sine_min_m = 1e9;
  s.sine_max_m = -1e9;
  for (const auto& p : s.points)
    if (p.t_s > t_step_end + 1.0 / d.sine_frequency_Hz) {
      s.sine_min_m = std::min(s.sine_min_m, p.q_m);
      s.sine_max_m = std::max(s.sine_max_m, p.q_m);
    }
  s.H_change_J = s.points.back().H_J - s.points.front().H_J;
  s.energy_balance_error = std::abs(s.H_change_J - s.energy.predicted_change_J()) /
                           std::max(s.energy.abs_input_J, 1e-30);
  return s;
}

}  // namespace hasel::sim
