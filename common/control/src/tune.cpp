#include "hasel/control/tune.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <unsupported/Eigen/MatrixFunctions>

namespace hasel::control {

double tracking_cost(const Metrics& m, double span) {
  if (!m.finite) return 1e6;
  double c = m.rms_error_m / std::max(span, 1e-6);
  c += m.max_er_plateau;  // the paper's e_r, worst plateau
  for (const auto& s : m.sines)
    c += std::fabs(1.0 - s.amplitude_ratio) + std::fabs(s.phase_lag_deg) / 90.0;
  for (const auto& l : m.loads)
    c += (l.recovery_s < 0 ? 5.0 : l.recovery_s) * 0.2 + std::fabs(l.ss_error_m) / span;
  c += 2.0 * m.saturated_fraction;  // the voltage limit: a controller that lives on it is bad
  return c;
}

double stability_margin(const ControllerConfig& c, const model::ModelParams& params, double q_lo,
                        double q_hi, double gain_factor) {
  // Sampled-data loop, linearised: over a period the charge is C V_k (r C << T), the mechanics
  // see it held; state (dq, dv, dQ, dx_c), full-state feedback (estimator left out).
  const double T = c.period_s;
  const double r = params.r_ohm;
  // Every feedback gain x gain_factor: the check is a gain margin, not just stability.
  IdaPbcGains k = c.gains;
  k.alpha1_A_per_N *= gain_factor;
  k.alpha2_C_per_m *= gain_factor;
  k.kQ_per_F *= gain_factor;
  k.Ki_ohm_per_F *= gain_factor;
  const double Kp = k.alpha1_A_per_N * r * k.kp_N_per_m, Kd = k.alpha2_C_per_m * r;
  double rho_max = 0;
  for (int iq = 0; iq <= 4; ++iq) {
    const double q0 = q_lo + (q_hi - q_lo) * iq / 4.0;
    for (double ms : {0.8, 1.0, 1.2})
      for (double ks : {0.9, 1.0, 1.1}) {
        PlantConfig pc;
        pc.params = params;
        pc.stiffness_scale = ks;
        const model::HaselModel plant(scaled_plant_params(pc), c.nominal_mass_kg * ms);
        const model::HaselModel ctl(params, c.nominal_mass_kg);
        const double V2 = plant.static_voltage_squared(q0);
        if (!(V2 > 0)) continue;
        const double V0 = std::sqrt(V2);
        const auto s = plant.stroke_terms(q0);
        const double Q0 = s.C * V0, m = plant.mass();
        auto dHdq = [&](double q, double Q) { return plant.gradient({q, 0.0, Q}).q; };
        const double h = 1e-8, hQ = Q0 * 1e-6;
        const double kq = (dHdq(q0 + h, Q0) - dHdq(q0 - h, Q0)) / (2 * h);
        const double gQ = -(dHdq(q0, Q0 + hQ) - dHdq(q0, Q0 - hQ)) / (2 * hQ);
        Eigen::Matrix3d Ac = Eigen::Matrix3d::Zero();
        Ac(0, 1) = 1;
        Ac(1, 0) = -kq / m;
        Ac(1, 1) = -s.b / m;
        Ac(1, 2) = gQ / m;
        const Eigen::Matrix3d Ad = (Ac * T).exp();  // (dq, dv) with dQ held
        const auto sc = ctl.stroke_terms(q0);
        // dV = a . (dq, dv, dQ, dxc)
        const double ui = c.integral_action ? k.Ki_ohm_per_F / r : 0.0;
        const double sgn = c.integral_form == IntegralForm::kCorrected ? -1.0 : 1.0;
        Eigen::RowVector4d a;
        a << -Kp - Q0 * sc.dC_dq / (sc.C * sc.C), -Kd, -k.kQ_per_F + 1.0 / sc.C + sgn * ui,
            -sgn * ui;
        Eigen::Matrix4d M = Eigen::Matrix4d::Zero();
        M.block<2, 3>(0, 0) = Ad.block<2, 3>(0, 0);
        // dQ_{k+1} = C dV_k + C' V0 dq_k
        M.row(2) = s.C * a;
        M(2, 0) += s.dC_dq * V0;
        if (c.integral_action) {
          M(3, 0) = -T * k.alpha1_A_per_N * k.kp_N_per_m;
          M(3, 1) = -T * k.alpha2_C_per_m;
          M(3, 3) = 1.0;
        } else {
          M(3, 3) = 0.0;
        }
        const auto ev = M.eigenvalues();
        for (int i = 0; i < 4; ++i) rho_max = std::max(rho_max, std::abs(ev[i]));
      }
  }
  return 1.0 - rho_max;
}

TuneScore evaluate(const ControllerFile& c, const std::vector<TuneCase>& cases) {
  TuneScore s;
  const auto params =
      cases.empty() ? model::default_rig_params() : cases[0].config.controller_model;
  s.stability_margin = stability_margin(c.controller, params, 0.5e-3, 5e-3, 1.5);
  for (const auto& tc : cases) {
    const auto cfg = with_controller(tc.config, c);
    const auto r = run_closed_loop(cfg);
    double lo = 1e9, hi = -1e9;
    for (const auto& row : r.rows) {
      lo = std::min(lo, row.q_ref_m);
      hi = std::max(hi, row.q_ref_m);
    }
    CaseScore cs{tc.name, tracking_cost(r.metrics, hi - lo), r.metrics};
    if (r.failed) cs.cost = 1e6;
    s.cost += tc.weight * cs.cost;
    s.cases.push_back(std::move(cs));
  }
  return s;
}

ControllerFile tune(const ControllerFile& start, const std::vector<TuneCase>& cases,
                    const TuneOptions& opt, TuneScore* before, TuneScore* after) {
  // Coordinates in log space: a1 (kp stays: only a1 kp matters), a2, kQ, Ki when IA is on.
  auto get = [](const ControllerFile& f) {
    const auto& g = f.controller.gains;
    std::vector<double> x{std::log(g.alpha1_A_per_N), std::log(g.alpha2_C_per_m),
                          std::log(g.kQ_per_F)};
    if (f.controller.integral_action) x.push_back(std::log(g.Ki_ohm_per_F));
    return x;
  };
  auto put = [&](std::vector<double> x) {
    ControllerFile f = start;
    auto& g = f.controller.gains;
    g.alpha1_A_per_N = std::exp(x[0]);
    g.alpha2_C_per_m = std::exp(x[1]);
    g.kQ_per_F = std::exp(x[2]);
    if (x.size() > 3) g.Ki_ohm_per_F = std::exp(x[3]);
    return f;
  };
  auto score = [&](const ControllerFile& f) {
    TuneScore s = evaluate(f, cases);
    s.feasible = s.stability_margin >= opt.min_margin;
    for (const auto& c : s.cases)
      if (!c.metrics.finite) s.feasible = false;
    return s;
  };
  std::vector<double> x = get(start);
  TuneScore best = score(start);
  if (before) *before = best;
  ControllerFile best_file = start;
  int evals = 1;
  double step = 0.7;  // factor e^0.7 ~ 2
  while (evals < opt.max_evaluations && step > 0.05) {
    bool improved = false;
    for (std::size_t i = 0; i < x.size() && evals < opt.max_evaluations; ++i) {
      for (double dir : {+1.0, -1.0}) {
        if (evals >= opt.max_evaluations) break;
        auto y = x;
        y[i] += dir * step;
        const auto f = put(y);
        const auto s = score(f);
        ++evals;
        if (opt.progress) opt.progress(evals, s.feasible ? s.cost : INFINITY, f);
        if (s.feasible && (s.cost < best.cost || !best.feasible)) {
          best = s;
          best_file = f;
          x = y;
          improved = true;
          break;
        }
      }
    }
    if (!improved) step *= 0.5;
  }
  if (after) *after = best;
  return best_file;
}

}  // namespace hasel::control
