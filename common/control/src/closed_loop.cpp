#include "hasel/control/closed_loop.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <string>

namespace hasel::control {

sim::PiecewiseLinear AmplifierModel::drive(double t, double T, double command_V, double C_F) {
  const double target =
      std::clamp(std::isfinite(command_V) ? command_V : v_out_, cfg_.v_min_V, cfg_.v_max_V);
  const double slew = cfg_.i_max_A / std::max(C_F, 1e-15);  // [V/s]
  const double dv = target - v_out_;
  const double t_ramp = std::fabs(dv) / slew;
  std::vector<double> ts, vs;
  ts.push_back(t);
  vs.push_back(v_out_);
  if (t_ramp >= T) {
    ts.push_back(t + T);
    vs.push_back(v_out_ + (dv > 0 ? 1 : -1) * slew * T);
  } else if (t_ramp > 0) {
    ts.push_back(t + t_ramp);
    vs.push_back(target);
  }
  v_out_ = vs.back();
  return sim::PiecewiseLinear(std::move(ts), std::move(vs));
}

model::ModelParams scaled_plant_params(const PlantConfig& p) {
  model::ModelParams q = p.params;
  for (auto* s : {&q.v, &q.h}) {
    s->theta0_N_per_m *= p.stiffness_scale;
    s->theta1_N_per_m2 *= p.stiffness_scale;
  }
  return q;
}

ClosedLoopResult run_closed_loop(const ClosedLoopConfig& cfg) {
  ClosedLoopResult res;
  const double T = cfg.period_s;
  const double duration = cfg.duration_s > 0 ? cfg.duration_s : cfg.reference.duration_s();
  const auto plant_params = scaled_plant_params(cfg.plant);
  sim::SimOptions opt;
  opt.rtol = cfg.plant.rtol;
  opt.max_steps_per_call = 50000;
  // The input kinks at every period start (and at each ramp end): BDF order 3 at most, the
  // orders 4 and 5 mostly fail error tests there. Fig. 8 at rtol 1e-6 against order 5: 0.6 %
  // fewer steps, 16 % fewer error-test failures, 6 % fewer right-hand sides, 13 % fewer
  // instructions (CPU 1.34 -> 1.15 s); over all deploy/scenarios 12 % fewer instructions,
  // order 4 in between.
  opt.max_order = 3;
  sim::Simulator sim(plant_params, cfg.plant.effects, cfg.plant.load_mass_kg * cfg.plant.mass_scale,
                     opt);
  sim.reset({std::max(cfg.start_m, 0.0), 0.0, 0.0}, 0.0);
  SensorAcquisition sensors(cfg.sensors);
  AmplifierModel amp(cfg.amplifier);
  ControllerNode node(cfg.controller_model, cfg.controller, cfg.estimator, cfg.reference,
                      cfg.amplifier.gain_V_per_V);
  node.reset(0.0, cfg.start_m);
  // The result is held in memory: refuse a run whose rows would not fit, with the figure,
  // instead of a bare std::bad_alloc (a scenario of 1e9 s is 1e12 rows).
  if (!std::isfinite(duration) || duration < 0) {
    throw std::invalid_argument("closed loop: duration_s must be finite and >= 0, got " +
                                std::to_string(duration));
  }
  const double rows = std::floor(duration / T + 1e-9) + 1;
  const double bytes = rows * (sizeof(ClosedLoopRow) + sizeof(double));
  if (bytes > kMaxClosedLoopBytes) {
    char msg[256];
    std::snprintf(msg, sizeof msg,
                  "closed loop: %.0f s at %.3g s per period is %.3g rows (%.3g GB in memory), "
                  "more than the %.3g GB limit: shorten the run",
                  duration, T, rows, bytes * 1e-9, kMaxClosedLoopBytes * 1e-9);
    throw std::length_error(msg);
  }
  const auto n = static_cast<std::size_t>(rows) - 1;
  res.rows.reserve(n + 1);
  std::size_t next_load = 0;
  double Q_prev = 0;
  std::vector<double> v_unsat;
  v_unsat.reserve(n + 1);
  try {
    for (std::size_t k = 0; k <= n; ++k) {
      const double tk = static_cast<double>(k) * T;
      while (next_load < cfg.plant.load_changes.size() &&
             cfg.plant.load_changes[next_load].t_s <= tk) {
        sim.advance_to(std::max(sim.time(), cfg.plant.load_changes[next_load].t_s));
        sim.set_load_mass(cfg.plant.load_changes[next_load].mass_kg * cfg.plant.mass_scale);
        ++next_load;
      }
      sim.advance_to(tk);
      const auto x = sim.state();
      SensorTruth truth;
      truth.t_s = tk;
      const sim::SimPoint now = sim.sample();  // q_meas_m: through a sensor delay, if any
      truth.q_m = now.q_meas_m;
      truth.v_out_V = amp.output();
      // An averaging current monitor: the charge delivered (leakage / retention included).
      truth.i_avg_A = k == 0 ? 0.0 : (sim.delivered_charge() - Q_prev) / T;
      Q_prev = sim.delivered_charge();
      const SensorSample s = sensors.acquire(truth);
      const Command c = node.step(s);
      ClosedLoopRow row{};
      row.t_s = tk;
      row.v_V = amp.output();
      row.q_m = x.q;
      row.p_kgmps = x.p;
      row.Q_C = x.Q;
      // i_A: the mean terminal current over the sample interval (t_{k-1}, t_k] (the charge
      // delivered over the period / T; 0 in the first row), as an averaging current monitor
      // reads it and as the models' sampled current is defined (docs/file-formats.md).
      // i_inst_A: the current at the sample instant t_k.
      row.i_A = truth.i_avg_A;
      row.i_inst_A = now.i_A;
      row.q_ref_m = c.ref.q_m;
      row.dq_ref_mps = c.ref.dq_mps;
      row.q_meas_m = s.q_m;
      row.q_est_m = c.q_est_m;
      row.p_est_kgmps = c.p_est_kgmps;
      row.Q_est_C = c.Q_est_C;
      row.v_cmd_V = c.v_cmd_V;
      row.v_mon_V = s.v_monitor_V;
      row.i_meas_A = s.i_A;
      row.u_i_V = c.ctl.u_i_V;
      row.x_c_C = c.ctl.x_c_C;
      row.Q_star_C = c.ctl.Q_star_C;
      row.load_mass_kg = sim.load_mass();
      res.rows.push_back(row);
      v_unsat.push_back(std::isfinite(c.ctl.v_unsat_V) ? c.ctl.v_unsat_V : c.v_cmd_V);
      if (k == n) break;
      const double C_load = sim.model().capacitance(std::max(x.q, 0.0));
      sim.set_input(amp.drive(tk, T, c.v_cmd_V, C_load));
    }
  } catch (const std::exception& e) {
    res.failed = true;
    res.error = e.what();
  }
  res.sim_steps = sim.steps_taken();
  std::vector<double> t, q, qr, v;
  for (const auto& r : res.rows) {
    t.push_back(r.t_s);
    q.push_back(r.q_m);
    qr.push_back(r.q_ref_m);
    v.push_back(r.v_cmd_V);
  }
  v_unsat.resize(v.size());
  std::vector<std::pair<double, double>> loads;
  for (const auto& l : cfg.plant.load_changes) loads.emplace_back(l.t_s, l.mass_kg);
  res.metrics = compute_metrics({t, q, qr, v, v_unsat}, cfg.reference, loads, cfg.metrics);
  if (res.failed) res.metrics.finite = false;
  return res;
}

io::Experiment to_experiment(const ClosedLoopResult& r, const ClosedLoopConfig& cfg) {
  io::Experiment e;
  auto col = [&](const char* name, auto get) {
    std::vector<double> v;
    v.reserve(r.rows.size());
    for (const auto& row : r.rows) v.push_back(get(row));
    e.columns.push_back(name);
    e.values.push_back(std::move(v));
  };
  col("t_s", [](const ClosedLoopRow& x) { return x.t_s; });
  col("v_V", [](const ClosedLoopRow& x) { return x.v_V; });
  col("q_m", [](const ClosedLoopRow& x) { return x.q_m; });
  col("i_A", [](const ClosedLoopRow& x) { return x.i_A; });
  col("i_inst_A", [](const ClosedLoopRow& x) { return x.i_inst_A; });
  col("p_kgmps", [](const ClosedLoopRow& x) { return x.p_kgmps; });
  col("Q_C", [](const ClosedLoopRow& x) { return x.Q_C; });
  col("q_ref_m", [](const ClosedLoopRow& x) { return x.q_ref_m; });
  col("dq_ref_mps", [](const ClosedLoopRow& x) { return x.dq_ref_mps; });
  col("v_cmd_V", [](const ClosedLoopRow& x) { return x.v_cmd_V; });
  col("q_meas_m", [](const ClosedLoopRow& x) { return x.q_meas_m; });
  col("q_est_m", [](const ClosedLoopRow& x) { return x.q_est_m; });
  col("p_est_kgmps", [](const ClosedLoopRow& x) { return x.p_est_kgmps; });
  col("Q_est_C", [](const ClosedLoopRow& x) { return x.Q_est_C; });
  col("v_mon_V", [](const ClosedLoopRow& x) { return x.v_mon_V; });
  col("i_meas_A", [](const ClosedLoopRow& x) { return x.i_meas_A; });
  col("u_i_V", [](const ClosedLoopRow& x) { return x.u_i_V; });
  col("x_c_C", [](const ClosedLoopRow& x) { return x.x_c_C; });
  col("Q_star_C", [](const ClosedLoopRow& x) { return x.Q_star_C; });
  col("load_mass_kg", [](const ClosedLoopRow& x) { return x.load_mass_kg; });
  e.meta = {{"load_mass_kg", cfg.plant.load_mass_kg * cfg.plant.mass_scale},
            {"model_file", "(closed loop)"},
            {"description", "closed loop: " + cfg.name + " with " + cfg.controller.name},
            {"generator", "hasel experiment"},
            {"controller", cfg.controller.name},
            {"control_period_s", cfg.period_s},
            {"plant_mass_scale", cfg.plant.mass_scale},
            {"plant_stiffness_scale", cfg.plant.stiffness_scale},
            // The amplifier slews to each period's command (within microseconds at the
            // default limit) and holds it: v_V of row k+1 is the voltage over (t_k, t_k+1].
            {"v_between_samples", "hold"}};
  return e;
}

}  // namespace hasel::control
