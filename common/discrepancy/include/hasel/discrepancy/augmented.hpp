// The nominal port-Hamiltonian model plus catalogue effects, simulated with the measured voltage
// in the quasi-static electrical limit of common/identify (quasi_static.hpp), templated on the
// scalar so that Ceres Jets give exact gradients with respect to nominal and effect parameters.
// The effect terms are the shared equations of hasel/model/effects.hpp (model::effect_rates),
// the same the CVODE simulator integrates with the full electrical port.
//
// State X = (q, p, y, x_c, w, V_e): stroke, momentum, the retention branch's normalised charge
// y = Q2 / (kappa C(0)) [V], the creep branch's dashpot position x_c [m], the hysteresis state w
// [-] and the electrode voltage V_e [V] (only with amplifier_current_limit). The extra states only
// move when their effect is on; without hysteresis and current limit the integrator runs on the
// first four. Right-hand side (README.md has the derivation), V_n = V (or V_e with the limit):
//   qdot = p / m'                                    m' = s_m m   (load_mass_error)
//   without the limit: i = C' qdot V + C Vdot + i_n,  V_c = V - r i  (first order in r C)
//   with the limit:    i = sat((V - V_e)/r),  C V_e dot = i - i_n - C' qdot V_e,  V_c = V_e
//   i_n  = G V_n + kappa C(0) ydot                   (leakage, charge_retention)
//   V2   = y C(0) / C(q),  ydot = (V_n - V2) / tau2  (charge_retention)
//   dH/dq = dH_s/dq - S(V_c^2) C'/2 - kappa V2^2 C'/2 + m' g + k_c (q - x_c) + F_h w
//   pdot = -dH/dq - b(q) qdot - F_c tanh(qdot / v_eps)
//   x_c dot = (q - x_c) / tau_c,  x_h w dot = qdot - |qdot|_e w
//   S(u) = u, or the smoothed (u - V_on^2)^+ with the zipping threshold.
// Output: q(t - tau_d) (sensor_delay, linear interpolation between samples), i.
// Load changes (LoadEvent): the mass m changes at the first sample at or after the event's
// time, momentum kept (an inelastic change, as in the CVODE simulator's set_load_mass).
// Integrator: the SDIRK3 of quasi_static.hpp on four (or six) states, 2 substeps per sample by
// default, Newton in double with the exact Jacobian (Jets), one derivative-carrying Newton step
// in T. Contacts by projection (q, p pinned; the hysteresis state does not move while pinned,
// as in the CVODE simulator, where qdot = 0 on a stop).
#pragma once

#include <ceres/jet.h>

#include <Eigen/Dense>
#include <algorithm>
#include <array>
#include <cmath>
#include <stdexcept>
#include <type_traits>
#include <vector>

#include "hasel/discrepancy/effects.hpp"
#include "hasel/identify/quasi_static.hpp"
#include "hasel/model/hasel_model.hpp"

namespace hasel::discrepancy {

/// A change of the load mass during a record (from the CSV's load_mass_kg column or the
/// sidecar's load_changes list; see diagnose.hpp's load_events()).
struct LoadEvent {
  double t_s = 0, mass_kg = 0;
};

struct AugOptions {
  int substeps = 2;
  int max_newton = 12;
  /// V between the samples t_k, t_k+1: false linear (a sampled continuous voltage); true held
  /// at v_k+1 (an amplifier that reaches each period's command within a small part of the
  /// period and holds it, the sampled v_k+1 being that command: `hasel experiment`'s records,
  /// sidecar "v_between_samples": "hold"). The current stays the interval mean either way.
  bool input_hold = false;
};

template <typename T>
struct AugTrajectory {
  std::vector<T> q;       ///< measured-stroke prediction (delayed when sensor_delay is on) [m]
  std::vector<T> q_true;  ///< stroke without the sensor delay [m]
  std::vector<T> i;       ///< terminal current [A]
  std::vector<T> y, xc;   ///< extra states (retention, creep)
  std::vector<T> w, ve;   ///< extra states (hysteresis, electrode voltage with the current limit)
  long newton_failures = 0;
};

namespace detail {

using identify::detail::value_of;
using model::smooth_positive;

constexpr int kMaxStates = 6;

template <typename T>
struct AugModelT {
  model::HaselModelT<T> mdl;
  EffectParamsT<T> e;
  double C0 = 1e-9;  ///< C(q = 0) of the nominal values: normalisation of the retention state
};

template <typename T>
struct AugDeriv {
  T d[kMaxStates];
  T i;
};

/// States the integrator has to carry for these effects (4, or 6 with hysteresis / limit).
inline int aug_states(const EffectParams& e) {
  return e.on(Effect::kHysteresis) || e.on(Effect::kAmplifierCurrentLimit) ? 6 : 4;
}

template <typename T>
AugDeriv<T> aug_rhs(const AugModelT<T>& M, const T* X, const T& V, const T& Vdot) {
  const auto s = M.mdl.stroke_terms(X[0]);
  const T m = M.mdl.mass();
  const auto& P = M.mdl.params();
  const auto& e = M.e;
  const bool limit = e.on(Effect::kAmplifierCurrentLimit);
  AugDeriv<T> o;
  const T qdot = X[1] / m;
  const T Vn = limit ? X[5] : V;
  const auto r = model::effect_rates(e, M.C0, X[0], qdot, s.C, s.dC_dq, Vn, X[2], X[3], X[4]);
  T i, Vc;
  if (limit) {
    i = model::amplifier_current(e, (V - X[5]) / P.r_ohm);
    Vc = X[5];
    o.d[5] = (i - r.i_node - s.dC_dq * qdot * X[5]) / s.C;
  } else {
    i = s.dC_dq * qdot * V + s.C * Vdot + r.i_node;
    Vc = V - P.r_ohm * i;
    o.d[5] = T(0);
  }
  const T force = m * P.g_m_per_s2 + s.dHs_dq + r.dH_dq -
                  model::electrostatic_square(e, Vc * Vc) * s.dC_dq / T(2);
  o.d[0] = qdot;
  o.d[1] = -force - s.b * qdot - r.friction;
  o.d[2] = r.y_dot;
  o.d[3] = r.xc_dot;
  o.d[4] = r.w_dot;
  o.i = i;
  return o;
}

/// Net static force dH/dq at p = 0 for constant V (extra states at their equilibrium, w = 0).
template <typename T>
T aug_static_force(const AugModelT<T>& M, const T& q, const T& V) {
  T X[kMaxStates] = {q, T(0), T(0), q, T(0), V};
  if (M.e.on(Effect::kChargeRetention)) X[2] = V * M.mdl.stroke_terms(q).C / T(M.C0);
  const auto d = aug_rhs(M, X, V, T(0));
  return -d.d[1];
}

/// The integrator on the first NS states (the others stay at their initial values).
template <int NS, typename T>
AugTrajectory<T> simulate_augmented_n(const model::ModelParamsT<T>& params,
                                      const EffectParamsT<T>& effects, double mass_kg,
                                      const std::vector<double>& t, const std::vector<double>& v,
                                      const AugOptions& opt, const std::vector<LoadEvent>& loads) {
  using identify::detail::kA;
  using identify::detail::kC;
  using identify::detail::kGamma;
  using JN = ceres::Jet<double, NS>;
  using MatN = Eigen::Matrix<double, NS, NS>;
  using VecN = Eigen::Matrix<double, NS, 1>;
  using E = EffectParamId;
  const model::ModelParams pd = model::param_values(params);
  const EffectParams ed = effects.template map<double>([](const T& x) { return value_of(x); });
  const double C0 = model::HaselModel(pd, 0.1).capacitance(0.0);
  auto model_mass = [&](double load_kg) {
    return effects.on(Effect::kLoadMassError) ? T(load_kg) * effects[E::kMassScale] : T(load_kg);
  };
  const T mT = model_mass(mass_kg);
  const double m = value_of(mT);
  AugModelT<T> MT{model::HaselModelT<T>(params, mT), effects, C0};
  AugModelT<double> MD{model::HaselModel(pd, m), ed, C0};
  AugModelT<JN> MJ{model::HaselModelT<JN>(pd.cast<JN>(), JN(m)),
                   ed.map<JN>([](double x) { return JN(x); }), C0};
  std::size_t next_load = 0;
  const T q_max_T = MT.mdl.full_zip_stroke();
  const double q_max = value_of(q_max_T);
  const std::size_t n = t.size();

  AugTrajectory<T> out;
  out.q_true.resize(n);
  out.i.resize(n);
  out.y.resize(n);
  out.xc.resize(n);
  out.w.resize(n);
  out.ve.resize(n);

  enum class Mode { kFree, kRest, kFull };
  Mode mode = Mode::kFree;
  std::array<T, kMaxStates> X{T(0), T(0), T(0), T(0), T(0), T(v[0])};
  {
    const double f0 = aug_static_force(MD, 0.0, v[0]);
    const double f1 = aug_static_force(MD, q_max, v[0]);
    if (f0 >= 0.0) {
      mode = Mode::kRest;
    } else if (f1 <= 0.0) {
      mode = Mode::kFull;
      X[0] = q_max_T;
    } else {
      double lo = 0.0, hi = q_max;
      for (int it = 0; it < 200 && hi - lo > 1e-15; ++it) {
        const double mid = 0.5 * (lo + hi);
        (aug_static_force(MD, mid, v[0]) < 0.0 ? lo : hi) = mid;
      }
      const double qe = 0.5 * (lo + hi);
      using J1 = ceres::Jet<double, 1>;
      const AugModelT<J1> M1{model::HaselModelT<J1>(pd.cast<J1>(), J1(m)),
                             ed.map<J1>([](double x) { return J1(x); }), C0};
      const J1 fj = aug_static_force(M1, J1(qe, 0), J1(v[0]));
      X[0] = T(qe) - aug_static_force(MT, T(qe), T(v[0])) / T(fj.v[0]);
    }
    X[3] = X[0];
    if (effects.on(Effect::kChargeRetention)) X[2] = T(v[0]) * MT.mdl.stroke_terms(X[0]).C / T(C0);
  }
  auto current = [&](std::size_t k) {
    const double vdot = k == 0 ? 0.0 : (v[k] - v[k - 1]) / (t[k] - t[k - 1]);
    return aug_rhs(MT, X.data(), T(v[k]), T(vdot)).i;
  };
  auto store = [&](std::size_t k) {
    out.q_true[k] = X[0];
    out.y[k] = X[2];
    out.xc[k] = X[3];
    out.w[k] = X[4];
    out.ve[k] = X[5];
    out.i[k] = current(k);
  };
  store(0);
  const double tol_abs[kMaxStates] = {1e-15, 1e-15 * m, 1e-10, 1e-15, 1e-12, 1e-9};
  const bool limit = NS == 6 && ed.on(Effect::kAmplifierCurrentLimit);
  const double knee = pd.r_ohm * ed[E::kIMax];  // width of the limit's knee in V_e [V]
  const int sub = std::max(1, opt.substeps);
  for (std::size_t k = 0; k + 1 < n; ++k) {
    while (next_load < loads.size() && loads[next_load].t_s <= t[k]) {
      const T mk = model_mass(loads[next_load].mass_kg);
      MT.mdl.set_mass(mk);
      MD.mdl.set_mass(value_of(mk));
      MJ.mdl.set_mass(JN(value_of(mk)));
      ++next_load;
    }
    const double h = (t[k + 1] - t[k]) / sub;
    const double slope = (v[k + 1] - v[k]) / (t[k + 1] - t[k]);
    for (int s = 0; s < sub; ++s) {
      const double ta = t[k] + s * h;
      // V between samples: linear, or held at the next sample's value (input_hold).
      auto volt = [&](double tt) { return opt.input_hold ? v[k + 1] : v[k] + (tt - t[k]) * slope; };
      double x0[kMaxStates], z[kMaxStates];
      for (int r = 0; r < kMaxStates; ++r) z[r] = x0[r] = value_of(X[r]);
      const T w_start = X[4];  // hysteresis state: frozen while the stack stays pinned
      std::array<std::array<double, NS>, 3> Kd{};
      std::array<std::array<T, NS>, 3> KT;
      for (int st = 0; st < 3; ++st) {
        const double Vs = volt(ta + kC[st] * h);
        double b[NS];
        for (int r = 0; r < NS; ++r) {
          b[r] = x0[r];
          for (int j = 0; j < st; ++j) b[r] += h * kA[st][j] * Kd[j][r];
        }
        MatN Jm = MatN::Identity();
        auto eval = [&](VecN& g) {
          JN Z[kMaxStates];
          for (int r = 0; r < kMaxStates; ++r) Z[r] = r < NS ? JN(z[r], r) : JN(z[r]);
          const auto f = aug_rhs(MJ, Z, JN(Vs), JN(slope));
          for (int r = 0; r < NS; ++r) {
            g[r] = z[r] - b[r] - h * kGamma * f.d[r].a;
            for (int c = 0; c < NS; ++c) Jm(r, c) = (r == c ? 1.0 : 0.0) - h * kGamma * f.d[r].v[c];
          }
        };
        VecN g;
        for (int it = 0; it <= opt.max_newton; ++it) {
          eval(g);
          if (it == opt.max_newton) {
            ++out.newton_failures;
            break;
          }
          const VecN dz = Jm.partialPivLu().solve(g);
          bool conv = true;
          const double u_before = Vs - z[5];
          for (int r = 0; r < NS; ++r) {
            z[r] -= dz[r];
            if (std::abs(dz[r]) > tol_abs[r] + 1e-13 * std::abs(z[r])) conv = false;
          }
          // Current limit: the series element's current is flat (saturated) on both sides of a
          // knee only r I_max wide, so a full step from the saturated side overshoots across
          // u = 0 into the opposite saturation and Newton cycles. Such a step is cut back to
          // inside the knee on its own side, where the slope is steep and Newton converges.
          if (limit && u_before * (Vs - z[5]) < 0.0 && std::abs(u_before) > 2 * knee) {
            z[5] = Vs - std::copysign(0.5 * knee, u_before);
            conv = false;
          }
          if (conv) {
            eval(g);  // Jacobian at the converged point
            break;
          }
        }
        for (int r = 0; r < NS; ++r) Kd[st][r] = (z[r] - b[r]) / (h * kGamma);
        if constexpr (std::is_same_v<T, double>) {
          for (int r = 0; r < NS; ++r) KT[st][r] = Kd[st][r];
          if (st == 2)
            for (int r = 0; r < NS; ++r) X[r] = z[r];
        } else {
          std::array<T, NS> bT;
          for (int r = 0; r < NS; ++r) {
            bT[r] = X[r];
            for (int j = 0; j < st; ++j) bT[r] += T(h * kA[st][j]) * KT[j][r];
          }
          T ZT[kMaxStates];
          for (int r = 0; r < kMaxStates; ++r) ZT[r] = r < NS ? T(z[r]) : X[r];
          const auto fT = aug_rhs(MT, ZT, T(Vs), T(slope));
          T G[NS];
          for (int r = 0; r < NS; ++r) G[r] = ZT[r] - bT[r] - T(h * kGamma) * fT.d[r];
          const MatN Mi = Jm.inverse();
          for (int r = 0; r < NS; ++r) {
            T zr = ZT[r];
            for (int c = 0; c < NS; ++c) zr -= T(Mi(r, c)) * G[c];
            KT[st][r] = (zr - bT[r]) / T(h * kGamma);
            if (st == 2) ZT[r] = zr;
          }
          if (st == 2)
            for (int r = 0; r < NS; ++r) X[r] = ZT[r];
        }
      }
      const double qn = value_of(X[0]);
      if (mode == Mode::kRest) {
        if (qn <= 0.0) {
          X[0] = T(0);
          X[1] = T(0);
          X[4] = w_start;
        } else {
          mode = Mode::kFree;
        }
      } else if (mode == Mode::kFull) {
        if (qn >= q_max) {
          X[0] = q_max_T;
          X[1] = T(0);
          X[4] = w_start;
        } else {
          mode = Mode::kFree;
        }
      } else if (qn < 0.0) {
        X[0] = T(0);
        X[1] = T(0);
        mode = Mode::kRest;
      } else if (qn > q_max) {
        X[0] = q_max_T;
        X[1] = T(0);
        mode = Mode::kFull;
      }
    }
    store(k + 1);
  }
  // Sensor delay: q_meas(t_k) = q(t_k - tau), linear interpolation on the sample grid.
  if (effects.on(Effect::kSensorDelay)) {
    const double dt = (t.back() - t.front()) / static_cast<double>(n - 1);
    const T u = effects[E::kDelay] / T(dt);
    const double ud = std::max(0.0, value_of(u));
    const long j0 = static_cast<long>(std::floor(ud));
    const T frac = u - T(static_cast<double>(j0));
    out.q.resize(n);
    for (std::size_t k = 0; k < n; ++k) {
      const long a = std::max<long>(0, static_cast<long>(k) - j0);
      const long b = std::max<long>(0, static_cast<long>(k) - j0 - 1);
      out.q[k] = (T(1) - frac) * out.q_true[a] + frac * out.q_true[b];
    }
  } else {
    out.q = out.q_true;
  }
  model::add_output_effects(effects, C0, t, v, out.q, out.i);
  return out;
}

}  // namespace detail

/// C(q = 0) of a parameter set (the retention normalisation).
inline double rest_capacitance(const model::ModelParams& p) {
  return model::HaselModel(p, 0.1).capacitance(0.0);
}

/// Simulates nominal + effects from the static equilibrium for v[0] with the load mass_kg,
/// changed by `loads` (sorted by time) during the record.
template <typename T>
AugTrajectory<T> simulate_augmented(const model::ModelParamsT<T>& params,
                                    const EffectParamsT<T>& effects, double mass_kg,
                                    const std::vector<double>& t, const std::vector<double>& v,
                                    const AugOptions& opt = {},
                                    const std::vector<LoadEvent>& loads = {}) {
  if (t.size() != v.size() || t.size() < 2)
    throw std::runtime_error("simulate_augmented: t and v must have equal length >= 2");
  if (effects.on(Effect::kHysteresis) || effects.on(Effect::kAmplifierCurrentLimit))
    return detail::simulate_augmented_n<6>(params, effects, mass_kg, t, v, opt, loads);
  return detail::simulate_augmented_n<4>(params, effects, mass_kg, t, v, opt, loads);
}

}  // namespace hasel::discrepancy
