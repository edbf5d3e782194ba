#include "hasel/control/tune.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <atomic>
#include <cmath>
#include <complex>
#include <cstdio>
#include <stdexcept>
#include <thread>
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

namespace {

/// The sampled loop linearised at one stroke and plant: plant x = (dq, dv, dQ),
/// x+ = A x + B dV; controller dV = a x + a_c x_c, x_c+ = x_c + E x (IA only).
struct LinearLoop {
  Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
  Eigen::Vector3d B = Eigen::Vector3d::Zero();
  Eigen::RowVector3d a = Eigen::RowVector3d::Zero(), E = Eigen::RowVector3d::Zero();
  double a_c = 0;
  bool integral = false;
};

/// false where the plant has no static voltage for q0 (outside its range).
bool linearise(const ControllerConfig& c, const model::ModelParams& params, double q0,
               double mass_scale, double stiffness_scale, double gain_factor, LinearLoop& L) {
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
  PlantConfig pc;
  pc.params = params;
  pc.stiffness_scale = stiffness_scale;
  const model::HaselModel plant(scaled_plant_params(pc), c.nominal_mass_kg * mass_scale);
  const model::HaselModel ctl(params, c.nominal_mass_kg);
  const double V2 = plant.static_voltage_squared(q0);
  if (!(V2 > 0)) return false;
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
  L.A.block<2, 3>(0, 0) = Ad.block<2, 3>(0, 0);
  L.A(2, 0) = s.dC_dq * V0;  // dQ_{k+1} = C dV_k + C' V0 dq_k
  L.B(2) = s.C;
  const auto sc = ctl.stroke_terms(q0);
  const double ui = c.integral_action ? k.Ki_ohm_per_F / r : 0.0;
  const double sgn = c.integral_form == IntegralForm::kCorrected ? -1.0 : 1.0;
  L.a << -Kp - Q0 * sc.dC_dq / (sc.C * sc.C), -Kd, -k.kQ_per_F + 1.0 / sc.C + sgn * ui;
  L.a_c = -sgn * ui;
  L.integral = c.integral_action;
  if (L.integral) L.E << -T * k.alpha1_A_per_N * k.kp_N_per_m, -T * k.alpha2_C_per_m, 0.0;
  return true;
}

/// Spectral radius of the closed loop with the whole feedback (dV = a y + a_c x_c) times
/// loop_gain and the measured mechanics (dq, dv) reaching the controller `delay_s` late
/// (linear interpolation between the periods around it); the charge is not delayed.
double closed_loop_radius(const LinearLoop& L, double T, double loop_gain, double delay_s) {
  const double d = std::max(0.0, delay_s) / T;
  const int n = static_cast<int>(std::floor(d));
  const double f = d - n;
  const int nh = d > 0 ? n + 1 : 0;  // past (dq, dv) kept: h_1 .. h_nh
  const int N = 4 + 2 * nh;
  Eigen::MatrixXd M = Eigen::MatrixXd::Zero(N, N);
  // y = (dq, dv) delayed, dQ now: rows of a selection S (2 x N) for the delayed part.
  Eigen::MatrixXd S = Eigen::MatrixXd::Zero(2, N);
  auto hist = [&](int j) { return j == 0 ? 0 : 4 + 2 * (j - 1); };  // column of h_j (h_0 = now)
  S.block(0, hist(n), 2, 2) += (1 - f) * Eigen::Matrix2d::Identity();
  if (f > 0) S.block(0, hist(n + 1), 2, 2) += f * Eigen::Matrix2d::Identity();
  Eigen::RowVectorXd K = Eigen::RowVectorXd::Zero(N);  // dV = K x_full
  K += L.a.head<2>() * S;
  K(2) += L.a(2);
  K(3) += L.a_c;
  K *= loop_gain;
  M.block(0, 0, 3, 3) = L.A;
  M.block(0, 0, 3, N) += L.B * K;
  if (L.integral) {
    M.row(3) = L.E.head<2>() * S;
    M(3, 3) += 1.0;
  }
  for (int j = 1; j <= nh; ++j) {
    if (j == 1) {
      M.block(hist(1), 0, 2, 2) = Eigen::Matrix2d::Identity();
    } else {
      M.block(hist(j), hist(j - 1), 2, 2) = Eigen::Matrix2d::Identity();
    }
  }
  return M.eigenvalues().cwiseAbs().maxCoeff();
}

/// The first x in (x0, x1] where stable(x) turns false, scanning n steps then bisecting;
/// x1 if it never does.
template <typename F>
double first_unstable(double x0, double x1, int n, F stable) {
  double lo = x0;
  for (int i = 1; i <= n; ++i) {
    const double x = x0 + (x1 - x0) * i / n;
    if (!stable(x)) {
      double hi = x;
      for (int k = 0; k < 12; ++k) {
        const double mid = 0.5 * (lo + hi);
        (stable(mid) ? lo : hi) = mid;
      }
      return 0.5 * (lo + hi);
    }
    lo = x;
  }
  return x1;
}

/// The strokes and plants every linear check visits.
template <typename F>
void for_each_linearisation(const ControllerConfig& c, const model::ModelParams& params,
                            double q_lo, double q_hi, double gain_factor, F f) {
  for (int iq = 0; iq <= 4; ++iq) {
    const double q0 = q_lo + (q_hi - q_lo) * iq / 4.0;
    for (double ms : {0.8, 1.0, 1.2})
      for (double ks : {0.9, 1.0, 1.1}) {
        LinearLoop L;
        if (linearise(c, params, q0, ms, ks, gain_factor, L)) f(L);
      }
  }
}

}  // namespace

double stability_margin(const ControllerConfig& c, const model::ModelParams& params, double q_lo,
                        double q_hi, double gain_factor) {
  double rho_max = 0;
  for_each_linearisation(c, params, q_lo, q_hi, gain_factor, [&](const LinearLoop& L) {
    Eigen::Matrix4d M = Eigen::Matrix4d::Zero();
    M.block<3, 3>(0, 0) = L.A + L.B * L.a;
    M.block<3, 1>(0, 3) = L.B * L.a_c;
    M.block<1, 3>(3, 0) = L.E;
    M(3, 3) = L.integral ? 1.0 : 0.0;
    const auto ev = M.eigenvalues();
    for (int i = 0; i < 4; ++i) rho_max = std::max(rho_max, std::abs(ev[i]));
  });
  return 1.0 - rho_max;
}

LoopMargins loop_margins(const ControllerConfig& c, const model::ModelParams& params, double q_lo,
                         double q_hi) {
  LoopMargins out;
  const double T = c.period_s;
  const double kPi = 3.14159265358979323846;
  out.gain_margin_dB = out.phase_margin_deg = out.delay_margin_s = INFINITY;
  for_each_linearisation(c, params, q_lo, q_hi, 1.0, [&](const LinearLoop& L) {
    auto stable_gain = [&](double db) {
      return closed_loop_radius(L, T, std::pow(10.0, db / 20), 0.0) < 1.0;
    };
    if (!stable_gain(0.0)) {  // unstable as it is: no margin left
      out.gain_margin_dB = std::min(out.gain_margin_dB, 0.0);
      out.delay_margin_s = 0;
      out.stable = false;
    } else {
      out.gain_margin_dB = std::min(out.gain_margin_dB, first_unstable(0.0, 40.0, 80, stable_gain));
      out.delay_margin_s =
          std::min(out.delay_margin_s, first_unstable(0.0, 20 * T, 80, [&](double tau) {
                     return closed_loop_radius(L, T, 1.0, tau) < 1.0;
                   }));
    }
    // Phase margin at the gain crossovers of L(z) = -K(z) P(z) on the unit circle.
    const int n = 3000;
    const double w_lo = 2 * kPi * 0.05, w_hi = kPi / T;
    double prev_mag = 0, prev_phase = 0, prev_w = 0;
    for (int i = 0; i < n; ++i) {
      const double w = w_lo * std::pow(w_hi / w_lo, i / double(n - 1));
      const std::complex<double> z = std::polar(1.0, w * T);
      const Eigen::Vector3cd P =
          (z * Eigen::Matrix3cd::Identity() - L.A.cast<std::complex<double>>())
              .partialPivLu()
              .solve(L.B.cast<std::complex<double>>());
      Eigen::RowVector3cd K = L.a.cast<std::complex<double>>();
      if (L.integral) K += L.a_c / (z - 1.0) * L.E.cast<std::complex<double>>();
      const std::complex<double> l = -(K * P)(0);
      const double mag = std::abs(l);
      const double phase = std::arg(l) * 180 / kPi;
      if (i > 0 && (prev_mag - 1) * (mag - 1) <= 0 && prev_mag != mag) {
        const double fr = (1 - prev_mag) / (mag - prev_mag);
        double dph = phase - prev_phase;  // the short way round
        while (dph > 180) dph -= 360;
        while (dph < -180) dph += 360;
        double pm = std::fmod(180 + prev_phase + fr * dph, 360.0);
        if (pm > 180) pm -= 360;
        if (pm <= -180) pm += 360;
        if (pm < out.phase_margin_deg) {
          out.phase_margin_deg = pm;
          out.crossover_Hz = (prev_w + fr * (w - prev_w)) / (2 * kPi);
        }
      }
      prev_mag = mag;
      prev_phase = phase;
      prev_w = w;
    }
  });
  return out;
}

std::vector<PlantVariant> robustness_set(double dm, double dk, double delay_s, double noise_m) {
  char name[96];
  std::vector<PlantVariant> out;
  auto add = [&](double ms, double ks, double d) {
    PlantVariant v;
    v.mass_scale = ms;
    v.stiffness_scale = ks;
    v.sensor_delay_s = d;
    v.q_noise_m = noise_m;
    std::snprintf(name, sizeof name, "m x%.2f k x%.2f +%.1f ms", ms, ks, d * 1e3);
    v.name = name;
    out.push_back(v);
  };
  for (double d : {0.0, delay_s / 2, delay_s}) add(1, 1, d);
  for (double d : {0.0, delay_s})
    for (double ms : {1 - dm, 1 + dm})
      for (double ks : {1 - dk, 1 + dk}) add(ms, ks, d);
  return out;
}

ClosedLoopConfig apply_variant(ClosedLoopConfig c, const PlantVariant& v) {
  if (!(v.mass_scale > 0) || !(v.stiffness_scale > 0) || !std::isfinite(v.mass_scale) ||
      !std::isfinite(v.stiffness_scale))
    throw std::invalid_argument("plant variant '" + v.name +
                                "': mass and stiffness scales must be finite and > 0");
  if (!(v.sensor_delay_s >= 0) || !std::isfinite(v.sensor_delay_s))
    throw std::invalid_argument("plant variant '" + v.name +
                                "': sensor delay must be finite and >= 0");
  if (!std::isfinite(v.q_noise_m))
    throw std::invalid_argument("plant variant '" + v.name + "': laser noise must be finite");
  c.plant.mass_scale *= v.mass_scale;
  c.plant.stiffness_scale *= v.stiffness_scale;
  if (v.sensor_delay_s > 0) {
    using model::EffectParamId;
    // On top of a delay the scenario's plant may already have.
    const double before = c.plant.effects.on(model::Effect::kSensorDelay)
                              ? c.plant.effects[EffectParamId::kDelay]
                              : 0.0;
    c.plant.effects.enable(model::Effect::kSensorDelay);
    c.plant.effects[EffectParamId::kDelay] = before + v.sensor_delay_s;
  }
  if (v.q_noise_m >= 0) c.sensors.q_noise_m = v.q_noise_m;
  c.name += " [" + v.name + "]";
  return c;
}

TuneScore evaluate(const ControllerFile& c, const std::vector<TuneCase>& cases,
                   const std::vector<PlantVariant>& variants, int threads) {
  TuneScore s;
  const auto params =
      cases.empty() ? model::default_rig_params() : cases[0].config.controller_model;
  s.stability_margin = stability_margin(c.controller, params, 0.5e-3, 5e-3, 1.5);
  const std::vector<PlantVariant> plants =
      variants.empty() ? std::vector<PlantVariant>{{}} : variants;
  struct Job {
    std::size_t case_index;
    const PlantVariant* variant;
    ClosedLoopConfig cfg;
  };
  std::vector<Job> jobs;
  for (std::size_t i = 0; i < cases.size(); ++i)
    for (const auto& v : plants) {
      const auto base = with_controller(cases[i].config, c);
      jobs.push_back({i, &v, variants.empty() ? base : apply_variant(base, v)});
    }
  std::vector<CaseScore> scores(jobs.size());
  std::atomic<std::size_t> next{0};
  auto work = [&] {
    for (std::size_t j; (j = next++) < jobs.size();) {
      const auto r = run_closed_loop(jobs[j].cfg);
      double lo = 1e9, hi = -1e9;
      for (const auto& row : r.rows) {
        lo = std::min(lo, row.q_ref_m);
        hi = std::max(hi, row.q_ref_m);
      }
      CaseScore cs{cases[jobs[j].case_index].name, jobs[j].variant->name,
                   tracking_cost(r.metrics, hi - lo), r.metrics};
      if (r.failed) cs.cost = 1e6;
      scores[j] = std::move(cs);
    }
  };
  std::vector<std::thread> pool;
  for (int t = 1; t < std::max(1, threads); ++t) pool.emplace_back(work);
  work();
  for (auto& t : pool) t.join();
  std::vector<double> worst(cases.size(), 0.0);
  for (std::size_t j = 0; j < jobs.size(); ++j)
    worst[jobs[j].case_index] = std::max(worst[jobs[j].case_index], scores[j].cost);
  for (std::size_t i = 0; i < cases.size(); ++i) s.cost += cases[i].weight * worst[i];
  s.cases = std::move(scores);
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
    TuneScore s = evaluate(f, cases, opt.variants, opt.threads);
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
