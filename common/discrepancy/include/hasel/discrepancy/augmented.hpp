// The nominal port-Hamiltonian model plus catalogue effects, simulated with the measured voltage
// in the quasi-static electrical limit of common/identify (quasi_static.hpp), templated on the
// scalar so that Ceres Jets give exact gradients with respect to nominal and effect parameters.
//
// State X = (q, p, y, x_c): stroke, momentum, the retention branch's normalised charge
// y = Q2 / (kappa C(0)) [V] and the creep branch's dashpot position x_c [m]. The extra states
// only move when their effect is on. Right-hand side (README.md has the derivation):
//   qdot = p / m'                                    m' = s_m m   (load_mass_error)
//   i    = C' qdot V + C Vdot  [+ G V]  [+ kappa C(0) ydot]       (leakage, charge_retention)
//   V_c  = V - r i                                   (first order in r C, as in identify)
//   V2   = y C(0) / C(q),  ydot = (V - V2) / tau2    (charge_retention)
//   dH/dq = dH_s/dq - S(V_c^2) C'/2 - kappa V2^2 C'/2 + m' g + k_c (q - x_c)
//   pdot = -dH/dq - b(q) qdot - F_c tanh(qdot / v_eps)
//   x_c dot = (q - x_c) / tau_c                      (viscoelastic_creep)
//   S(u) = u, or the smoothed (u - V_on^2)^+ with the zipping threshold.
// Output: q(t - tau_d) (sensor_delay, linear interpolation between samples), i.
// Integrator: the SDIRK3 of quasi_static.hpp on four states, 2 substeps per sample by default,
// Newton in double with the exact Jacobian (Jets), one derivative-carrying Newton step in T.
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

struct AugOptions {
  int substeps = 2;
  int max_newton = 12;
};

template <typename T>
struct AugTrajectory {
  std::vector<T> q;       ///< measured-stroke prediction (delayed when sensor_delay is on) [m]
  std::vector<T> q_true;  ///< stroke without the sensor delay [m]
  std::vector<T> i;       ///< terminal current [A]
  std::vector<T> y, xc;   ///< extra states
  long newton_failures = 0;
};

namespace detail {

using identify::detail::value_of;

template <typename T>
struct AugModelT {
  model::HaselModelT<T> mdl;
  EffectParamsT<T> e;
  double C0 = 1e-9;  ///< C(q = 0) of the nominal values: normalisation of the retention state
};

template <typename T>
struct AugDeriv {
  T d[4];
  T i;
};

template <typename T>
T smooth_positive(const T& u, const T& w) {
  using std::sqrt;
  return (u + sqrt(u * u + w * w)) / T(2);
}

template <typename T>
AugDeriv<T> aug_rhs(const AugModelT<T>& M, const T* X, const T& V, const T& Vdot) {
  using std::tanh;
  using E = EffectParamId;
  const auto s = M.mdl.stroke_terms(X[0]);
  const T m = M.mdl.mass();
  const auto& P = M.mdl.params();
  const auto& e = M.e;
  AugDeriv<T> o;
  const T qdot = X[1] / m;
  o.d[0] = qdot;
  o.d[2] = T(0);
  o.d[3] = T(0);
  T i = s.dC_dq * qdot * V + s.C * Vdot;
  T force = m * P.g_m_per_s2 + s.dHs_dq;
  if (e.on(Effect::kLeakage)) i += e[E::kLeakG] * V;
  if (e.on(Effect::kChargeRetention)) {
    const T V2 = X[2] * T(M.C0) / s.C;
    o.d[2] = (V - V2) / e[E::kRetTau];
    i += e[E::kRetKappa] * T(M.C0) * o.d[2];
    force -= e[E::kRetKappa] * V2 * V2 * s.dC_dq / T(2);
  }
  const T Vc = V - P.r_ohm * i;
  T Vc2 = Vc * Vc;
  if (e.on(Effect::kZippingThreshold)) {
    const T von2 = e[E::kVOn] * e[E::kVOn];
    Vc2 = smooth_positive(Vc2 - von2, T(0.2) * von2 + T(1.0));
  }
  force -= Vc2 * s.dC_dq / T(2);
  if (e.on(Effect::kViscoelasticCreep)) {
    force += e[E::kCreepK] * (X[0] - X[3]);
    o.d[3] = (X[0] - X[3]) / e[E::kCreepTau];
  }
  T pdot = -force - s.b * qdot;
  if (e.on(Effect::kCoulombFriction)) pdot -= e[E::kCoulombF] * tanh(qdot / T(kCoulombVelocity));
  o.d[1] = pdot;
  o.i = i;
  return o;
}

/// Net static force dH/dq at p = 0 for constant V (extra states at their equilibrium).
template <typename T>
T aug_static_force(const AugModelT<T>& M, const T& q, const T& V) {
  using E = EffectParamId;
  T X[4] = {q, T(0), T(0), q};
  if (M.e.on(Effect::kChargeRetention)) X[2] = V * M.mdl.stroke_terms(q).C / T(M.C0);
  const auto d = aug_rhs(M, X, V, T(0));
  (void)E::kDelay;
  return -d.d[1];
}

}  // namespace detail

/// C(q = 0) of a parameter set (the retention normalisation).
inline double rest_capacitance(const model::ModelParams& p) {
  return model::HaselModel(p, 0.1).capacitance(0.0);
}

/// Simulates nominal + effects from the static equilibrium for v[0].
template <typename T>
AugTrajectory<T> simulate_augmented(const model::ModelParamsT<T>& params,
                                    const EffectParamsT<T>& effects, double mass_kg,
                                    const std::vector<double>& t, const std::vector<double>& v,
                                    const AugOptions& opt = {}) {
  using identify::detail::kA;
  using identify::detail::kC;
  using identify::detail::kGamma;
  using detail::value_of;
  using J4 = ceres::Jet<double, 4>;
  using E = EffectParamId;
  if (t.size() != v.size() || t.size() < 2)
    throw std::runtime_error("simulate_augmented: t and v must have equal length >= 2");
  const model::ModelParams pd = model::param_values(params);
  const EffectParams ed = effects.template map<double>([](const T& x) { return value_of(x); });
  const double C0 = rest_capacitance(pd);
  const T mT = effects.on(Effect::kLoadMassError) ? T(mass_kg) * effects[E::kMassScale] : T(mass_kg);
  const double m = value_of(mT);
  const detail::AugModelT<T> MT{model::HaselModelT<T>(params, mT), effects, C0};
  const detail::AugModelT<double> MD{model::HaselModel(pd, m), ed, C0};
  const detail::AugModelT<J4> MJ{model::HaselModelT<J4>(pd.cast<J4>(), J4(m)),
                                 ed.map<J4>([](double x) { return J4(x); }), C0};
  const T q_max_T = MT.mdl.full_zip_stroke();
  const double q_max = value_of(q_max_T);
  const std::size_t n = t.size();

  AugTrajectory<T> out;
  out.q_true.resize(n);
  out.i.resize(n);
  out.y.resize(n);
  out.xc.resize(n);

  enum class Mode { kFree, kRest, kFull };
  Mode mode = Mode::kFree;
  std::array<T, 4> X{T(0), T(0), T(0), T(0)};
  {
    const double f0 = detail::aug_static_force(MD, 0.0, v[0]);
    const double f1 = detail::aug_static_force(MD, q_max, v[0]);
    if (f0 >= 0.0) {
      mode = Mode::kRest;
    } else if (f1 <= 0.0) {
      mode = Mode::kFull;
      X[0] = q_max_T;
    } else {
      double lo = 0.0, hi = q_max;
      for (int it = 0; it < 200 && hi - lo > 1e-15; ++it) {
        const double mid = 0.5 * (lo + hi);
        (detail::aug_static_force(MD, mid, v[0]) < 0.0 ? lo : hi) = mid;
      }
      const double qe = 0.5 * (lo + hi);
      using J1 = ceres::Jet<double, 1>;
      const detail::AugModelT<J1> M1{model::HaselModelT<J1>(pd.cast<J1>(), J1(m)),
                                     ed.map<J1>([](double x) { return J1(x); }), C0};
      const J1 fj = detail::aug_static_force(M1, J1(qe, 0), J1(v[0]));
      X[0] = T(qe) - detail::aug_static_force(MT, T(qe), T(v[0])) / T(fj.v[0]);
    }
    X[3] = X[0];
    if (effects.on(Effect::kChargeRetention))
      X[2] = T(v[0]) * MT.mdl.stroke_terms(X[0]).C / T(C0);
  }
  auto current = [&](std::size_t k) {
    const double vdot = k == 0 ? 0.0 : (v[k] - v[k - 1]) / (t[k] - t[k - 1]);
    return detail::aug_rhs(MT, X.data(), T(v[k]), T(vdot)).i;
  };
  auto store = [&](std::size_t k) {
    out.q_true[k] = X[0];
    out.y[k] = X[2];
    out.xc[k] = X[3];
    out.i[k] = current(k);
  };
  store(0);
  const double tol_abs[4] = {1e-15, 1e-15 * m, 1e-10, 1e-15};
  const int sub = std::max(1, opt.substeps);
  for (std::size_t k = 0; k + 1 < n; ++k) {
    const double h = (t[k + 1] - t[k]) / sub;
    const double slope = (v[k + 1] - v[k]) / (t[k + 1] - t[k]);
    for (int s = 0; s < sub; ++s) {
      const double ta = t[k] + s * h;
      auto volt = [&](double tt) { return v[k] + (tt - t[k]) * slope; };
      double x0[4], z[4];
      for (int r = 0; r < 4; ++r) z[r] = x0[r] = value_of(X[r]);
      std::array<std::array<double, 4>, 3> Kd{};
      std::array<std::array<T, 4>, 3> KT;
      for (int st = 0; st < 3; ++st) {
        const double Vs = volt(ta + kC[st] * h);
        double b[4];
        for (int r = 0; r < 4; ++r) {
          b[r] = x0[r];
          for (int j = 0; j < st; ++j) b[r] += h * kA[st][j] * Kd[j][r];
        }
        Eigen::Matrix4d Jm = Eigen::Matrix4d::Identity();
        auto eval = [&](Eigen::Vector4d& g) {
          J4 Z[4];
          for (int r = 0; r < 4; ++r) Z[r] = J4(z[r], r);
          const auto f = detail::aug_rhs(MJ, Z, J4(Vs), J4(slope));
          for (int r = 0; r < 4; ++r) {
            g[r] = z[r] - b[r] - h * kGamma * f.d[r].a;
            for (int c = 0; c < 4; ++c) Jm(r, c) = (r == c ? 1.0 : 0.0) - h * kGamma * f.d[r].v[c];
          }
        };
        Eigen::Vector4d g;
        for (int it = 0; it <= opt.max_newton; ++it) {
          eval(g);
          if (it == opt.max_newton) {
            ++out.newton_failures;
            break;
          }
          const Eigen::Vector4d dz = Jm.partialPivLu().solve(g);
          bool conv = true;
          for (int r = 0; r < 4; ++r) {
            z[r] -= dz[r];
            if (std::abs(dz[r]) > tol_abs[r] + 1e-13 * std::abs(z[r])) conv = false;
          }
          if (conv) {
            eval(g);  // Jacobian at the converged point
            break;
          }
        }
        for (int r = 0; r < 4; ++r) Kd[st][r] = (z[r] - b[r]) / (h * kGamma);
        if constexpr (std::is_same_v<T, double>) {
          for (int r = 0; r < 4; ++r) KT[st][r] = Kd[st][r];
          if (st == 2)
            for (int r = 0; r < 4; ++r) X[r] = z[r];
        } else {
          std::array<T, 4> bT;
          for (int r = 0; r < 4; ++r) {
            bT[r] = X[r];
            for (int j = 0; j < st; ++j) bT[r] += T(h * kA[st][j]) * KT[j][r];
          }
          T ZT[4];
          for (int r = 0; r < 4; ++r) ZT[r] = T(z[r]);
          const auto fT = detail::aug_rhs(MT, ZT, T(Vs), T(slope));
          T G[4];
          for (int r = 0; r < 4; ++r) G[r] = ZT[r] - bT[r] - T(h * kGamma) * fT.d[r];
          const Eigen::Matrix4d Mi = Jm.inverse();
          for (int r = 0; r < 4; ++r) {
            T zr = ZT[r];
            for (int c = 0; c < 4; ++c) zr -= T(Mi(r, c)) * G[c];
            KT[st][r] = (zr - bT[r]) / T(h * kGamma);
            if (st == 2) ZT[r] = zr;
          }
          if (st == 2)
            for (int r = 0; r < 4; ++r) X[r] = ZT[r];
        }
      }
      const double qn = value_of(X[0]);
      if (mode == Mode::kRest) {
        if (qn <= 0.0) { X[0] = T(0); X[1] = T(0); } else { mode = Mode::kFree; }
      } else if (mode == Mode::kFull) {
        if (qn >= q_max) { X[0] = q_max_T; X[1] = T(0); } else { mode = Mode::kFree; }
      } else if (qn < 0.0) {
        X[0] = T(0); X[1] = T(0); mode = Mode::kRest;
      } else if (qn > q_max) {
        X[0] = q_max_T; X[1] = T(0); mode = Mode::kFull;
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
  return out;
}

}  // namespace hasel::discrepancy
