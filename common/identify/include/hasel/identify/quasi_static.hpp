// Output-error simulation of the HASEL model driven by a measured voltage, templated on the
// scalar so that Ceres Jets give the exact gradient of the simulated outputs with respect to
// the model parameters (no finite differences).
//
// Quasi-static electrical limit. In eq. (14) the charge obeys Qdot = (V - Q/C)/r with r C of a
// few microseconds, while the mechanics take milliseconds. For t >> r C the charge sits on its
// slow manifold Q = C(q) V (singular perturbation, error O(r C)), so
//   dH_c/dq = -Q^2 C'(q) / (2 C^2) = -V^2 C'(q) / 2,
// and the state reduces to x = (q, p):
//   qdot = p/m,   pdot = -(dH_s/dq - V^2 C'/2 + m g) - b(q) p/m                      (13)-(14)
// and the terminal current i = Qdot = d(C V)/dt = C'(q) qdot V + C(q) Vdot.
// First-order correction in r C: on the slow manifold Q/C = V - r i + O((r C)^2), i.e. the
// electrodes see V_c = V - r i. We use V_c in dH_c/dq; this keeps the electrical damping
// r (C' V)^2 qdot that the resistor adds to the mechanics (without it, ~5 % of the damping
// force is misattributed to the mechanical dampers lambda of eq. 33).
//
// Integrator: 3-stage, 3rd-order, L-stable SDIRK (Alexander 1977) on a fixed grid of
// `substeps` steps per sample interval, V linear between samples. Each stage is solved by
// Newton in double; for a Jet scalar one more Newton step in T (with the exact double
// Jacobian) carries the derivatives, which is the implicit function theorem: the result is the
// exact derivative of the discrete scheme, i.e. of the objective the optimiser sees.
//
// Contacts (as in common/sim): the stack cannot extend past q = 0 nor zip past full zip.
// Time stepping with projection: a step that ends beyond a stop is replaced by the pinned state
// (q at the stop, p = 0: an inelastic impact); a pinned state is released when a free step from
// it moves away from the stop.
#pragma once

#include <ceres/jet.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <type_traits>
#include <vector>

#include "hasel/identify/fixed_geometry.hpp"
#include "hasel/model/hasel_model.hpp"

namespace hasel::identify {

struct QuasiStaticOptions {
  int substeps = 2;             ///< SDIRK steps per sample interval (2: ~0.01 um at 500 Hz)
  int max_newton = 12;          ///< Newton iterations per stage (double precision)
  bool compute_current = true;  ///< false: leave i at 0 (saves one model evaluation a sample)
  /// The geometry parameters (A, L_p, L_e, w, t, N) carry no derivative: solve the geometry in
  /// double and lift it (fixed_geometry.hpp). Same values and derivatives, less Jet arithmetic.
  /// Must be false when A is an unknown.
  bool fixed_geometry = false;
  /// With fixed_geometry: a table of the geometry (built once for the parameters' geometry)
  /// for the Newton iterations; the converged stage is then corrected and differentiated with
  /// the exact geometry. Null: the exact geometry in every iteration.
  const GeometryTable* table = nullptr;
};

template <typename T>
struct QsTrajectory {
  std::vector<T> q;     ///< stroke at each sample        [m]
  std::vector<T> qdot;  ///< velocity                     [m/s]
  std::vector<T> i;     ///< terminal current             [A]
  long newton_failures = 0;
};

namespace detail {

template <typename T>
struct Mech {
  T qdot, pdot;
};

/// Right-hand side of the quasi-static mechanics for one scalar type (V and its slope Vdot).
/// Stroke terms, directly or from the geometry solved in double (`geom` non-null: the fixed
/// geometry parameters; `hint` the warm start of its solve).
template <typename T>
model::StrokeTerms<T> qs_terms(const model::HaselModelT<T>& mdl, const T& q,
                               const model::ModelParams* geom, double* hint) {
  if (geom) return stroke_terms_fixed_geometry(mdl, *geom, q, hint);
  return mdl.stroke_terms(q);
}

template <typename T>
Mech<T> qs_rhs_terms(const model::HaselModelT<T>& mdl, const model::StrokeTerms<T>& s, const T& p,
                     const T& V, const T& Vdot) {
  const T& m = mdl.mass();
  Mech<T> o;
  o.qdot = p / m;
  const T i = s.dC_dq * o.qdot * V + s.C * Vdot;  // d(C V)/dt
  const T Vc = V - mdl.params().r_ohm * i;        // first order in r C
  const T force = s.dHs_dq - Vc * Vc * s.dC_dq / T(2) + m * mdl.params().g_m_per_s2;  // dH/dq
  o.pdot = -force - s.b * o.qdot;
  return o;
}

template <typename T>
Mech<T> qs_rhs(const model::HaselModelT<T>& mdl, const T& q, const T& p, const T& V, const T& Vdot,
               const model::ModelParams* geom = nullptr, double* hint = nullptr) {
  return qs_rhs_terms(mdl, qs_terms(mdl, q, geom, hint), p, V, Vdot);
}

/// dH/dq at p = 0 (net downward force), quasi-static.
template <typename T>
T qs_force(const model::HaselModelT<T>& mdl, const T& q, const T& V) {
  const auto s = mdl.stroke_terms(q);
  return s.dHs_dq - V * V * s.dC_dq / T(2) + mdl.mass() * mdl.params().g_m_per_s2;
}

// Alexander's L-stable SDIRK3 (stiffly accurate: the last stage is the new state).
constexpr double kGamma = 0.43586652150845899941601945;
constexpr double kTau2 = (1.0 + kGamma) / 2.0;
constexpr double kB1 = -(6.0 * kGamma * kGamma - 16.0 * kGamma + 1.0) / 4.0;
constexpr double kB2 = (6.0 * kGamma * kGamma - 20.0 * kGamma + 5.0) / 4.0;
constexpr double kA[3][3] = {{kGamma, 0, 0}, {kTau2 - kGamma, kGamma, 0}, {kB1, kB2, kGamma}};
constexpr double kC[3] = {kGamma, kTau2, 1.0};

using J2 = ceres::Jet<double, 2>;

inline double value_of(double x) { return x; }
template <typename J>
double value_of(const J& x) {
  return x.a;
}

}  // namespace detail

/// Simulates from t[0] with the measured voltage v (same length as t, uniformly or not
/// uniformly sampled). The state starts at the static equilibrium for v[0] (q = 0 pinned when
/// the net force at rest points down). Throws std::runtime_error on mismatched inputs.
template <typename T>
QsTrajectory<T> simulate_quasi_static(const model::ModelParamsT<T>& params, double mass_kg,
                                      const std::vector<double>& t, const std::vector<double>& v,
                                      const QuasiStaticOptions& opt = {}) {
  using detail::J2;
  using detail::kA;
  using detail::kC;
  using detail::kGamma;
  if (t.size() != v.size() || t.size() < 2)
    throw std::runtime_error("simulate_quasi_static: t and v must have equal length >= 2");
  const model::HaselModelT<T> mT(params, T(mass_kg));
  const model::ModelParams pd = model::param_values(params);
  const model::HaselModel md(pd, mass_kg);
  const model::HaselModelT<J2> mj(pd.cast<J2>(), J2(mass_kg));
  const double m = mass_kg;
  const T q_max_T = mT.full_zip_stroke();
  const double q_max = detail::value_of(q_max_T);
  const std::size_t n = t.size();
  const model::ModelParams* geom = opt.fixed_geometry ? &pd : nullptr;
  // For T = double the direct evaluation is the cheaper one (no Jet at all).
  const model::ModelParams* geom_t = std::is_same_v<T, double> ? nullptr : geom;
  double hint_j = std::numeric_limits<double>::quiet_NaN(), hint_t = hint_j;

  QsTrajectory<T> out;
  out.q.resize(n);
  out.qdot.resize(n);
  out.i.resize(n);

  // Initial state: static equilibrium for v[0].
  enum class Mode { kFree, kRest, kFull };
  Mode mode = Mode::kFree;
  T q = T(0), p = T(0);
  {
    const double f0 = detail::qs_force(md, 0.0, v[0]);
    const double f1 = detail::qs_force(md, q_max, v[0]);
    if (f0 >= 0.0) {
      mode = Mode::kRest;
    } else if (f1 <= 0.0) {
      mode = Mode::kFull;
      q = q_max_T;
    } else {
      double lo = 0.0, hi = q_max;  // force(lo) < 0 < force(hi)
      for (int it = 0; it < 200 && hi - lo > 1e-15; ++it) {
        const double mid = 0.5 * (lo + hi);
        (detail::qs_force(md, mid, v[0]) < 0.0 ? lo : hi) = mid;
      }
      const double qe = 0.5 * (lo + hi);
      const J2 fj = detail::qs_force(mj, J2(qe, 0), J2(v[0]));
      // One Newton step in T carries dq_eq/dtheta (implicit function theorem).
      q = T(qe) - detail::qs_force(mT, T(qe), T(v[0])) / T(fj.v[0]);
    }
  }

  // Vdot at t_k: the slope of the interval ending at t_k. With V linear between samples the
  // quasi-static current d(C V)/dt jumps at each sample; the physical current (r C > 0) is
  // continuous and equals the left limit there.
  auto current = [&](std::size_t k, const T& qq, const T& qd) {
    if (!opt.compute_current) return T(0);
    const double vdot = k == 0 ? 0.0 : (v[k] - v[k - 1]) / (t[k] - t[k - 1]);
    const auto s = detail::qs_terms(mT, qq, geom_t, &hint_t);
    return s.dC_dq * qd * T(v[k]) + s.C * T(vdot);
  };
  out.q[0] = q;
  out.qdot[0] = p / T(m);
  out.i[0] = current(0, q, out.qdot[0]);

  const int sub = std::max(1, opt.substeps);
  for (std::size_t k = 0; k + 1 < n; ++k) {
    const double h = (t[k + 1] - t[k]) / sub;
    for (int s = 0; s < sub; ++s) {
      const double ta = t[k] + s * h;
      const double slope = (v[k + 1] - v[k]) / (t[k + 1] - t[k]);
      auto volt = [&](double tt) { return v[k] + (tt - t[k]) * slope; };
      // One SDIRK step from (q, p).
      const double qd0 = detail::value_of(q), pd0 = detail::value_of(p);
      std::array<double, 3> Kq_d{}, Kp_d{};
      std::array<T, 3> Kq, Kp;
      double zq = qd0, zp = pd0;
      for (int st = 0; st < 3; ++st) {
        const double Vs = volt(ta + kC[st] * h);
        double bq = qd0, bp = pd0;
        for (int j = 0; j < st; ++j) {
          bq += h * kA[st][j] * Kq_d[j];
          bp += h * kA[st][j] * Kp_d[j];
        }
        // Newton on G(z) = z - b - h gamma f(z) = 0 (predictor: the previous stage's z).
        double Jm[2][2] = {{1, 0}, {0, 1}};
        bool tabulated = false;  // an iteration used the table: correct with the exact point
        for (int it = 0; it <= opt.max_newton; ++it) {
          GeometryPoint gp_tab;
          const bool use_table = opt.table && geom && opt.table->lookup(zq / pd.n_pouches, &gp_tab);
          tabulated = tabulated || use_table;
          const auto fj =
              use_table
                  ? detail::qs_rhs_terms(mj, stroke_terms_at(mj, J2(zq, 0), gp_tab), J2(zp, 1),
                                         J2(Vs), J2(slope))
                  : detail::qs_rhs(mj, J2(zq, 0), J2(zp, 1), J2(Vs), J2(slope), geom, &hint_j);
          const double gq = zq - bq - h * kGamma * fj.qdot.a;
          const double gp = zp - bp - h * kGamma * fj.pdot.a;
          Jm[0][0] = 1.0 - h * kGamma * fj.qdot.v[0];
          Jm[0][1] = -h * kGamma * fj.qdot.v[1];
          Jm[1][0] = -h * kGamma * fj.pdot.v[0];
          Jm[1][1] = 1.0 - h * kGamma * fj.pdot.v[1];
          const double det = Jm[0][0] * Jm[1][1] - Jm[0][1] * Jm[1][0];
          const double dq = (Jm[1][1] * gq - Jm[0][1] * gp) / det;
          const double dp = (-Jm[1][0] * gq + Jm[0][0] * gp) / det;
          if (it == opt.max_newton) {
            ++out.newton_failures;
            break;
          }
          zq -= dq;
          zp -= dp;
          if (std::abs(dq) <= 1e-15 + 1e-13 * std::abs(zq) &&
              std::abs(dp) <= 1e-15 * m + 1e-13 * std::abs(zp)) {
            // Refresh the Jacobian at the converged point: the T step below needs it exact.
            const auto fe =
                detail::qs_rhs(mj, J2(zq, 0), J2(zp, 1), J2(Vs), J2(slope), geom, &hint_j);
            Jm[0][0] = 1.0 - h * kGamma * fe.qdot.v[0];
            Jm[0][1] = -h * kGamma * fe.qdot.v[1];
            Jm[1][0] = -h * kGamma * fe.pdot.v[0];
            Jm[1][1] = 1.0 - h * kGamma * fe.pdot.v[1];
            if (tabulated) {
              // One exact Newton step: the root of the exact stage equation (the table's root
              // is ~1e-10 relative from it). The T step below does the same with derivatives.
              if constexpr (std::is_same_v<T, double>) {
                const double ge_q = zq - bq - h * kGamma * fe.qdot.a;
                const double ge_p = zp - bp - h * kGamma * fe.pdot.a;
                const double dete = Jm[0][0] * Jm[1][1] - Jm[0][1] * Jm[1][0];
                zq -= (Jm[1][1] * ge_q - Jm[0][1] * ge_p) / dete;
                zp -= (-Jm[1][0] * ge_q + Jm[0][0] * ge_p) / dete;
              }
            }
            break;
          }
        }
        Kq_d[st] = (zq - bq) / (h * kGamma);
        Kp_d[st] = (zp - bp) / (h * kGamma);
        if constexpr (std::is_same_v<T, double>) {
          Kq[st] = Kq_d[st];
          Kp[st] = Kp_d[st];
          if (st == 2) {
            q = zq;
            p = zp;
          }
        } else {
          // Derivative-carrying Newton step: z_T = z - M^{-1} G_T(z), G_T with T-valued b, theta.
          T bqT = q, bpT = p;
          for (int j = 0; j < st; ++j) {
            bqT += T(h * kA[st][j]) * Kq[j];
            bpT += T(h * kA[st][j]) * Kp[j];
          }
          const auto fT = detail::qs_rhs(mT, T(zq), T(zp), T(Vs), T(slope), geom_t, &hint_t);
          const T gq = T(zq) - bqT - T(h * kGamma) * fT.qdot;
          const T gp = T(zp) - bpT - T(h * kGamma) * fT.pdot;
          const double det = Jm[0][0] * Jm[1][1] - Jm[0][1] * Jm[1][0];
          const T zqT = T(zq) - (T(Jm[1][1]) * gq - T(Jm[0][1]) * gp) / T(det);
          const T zpT = T(zp) - (T(-Jm[1][0]) * gq + T(Jm[0][0]) * gp) / T(det);
          Kq[st] = (zqT - bqT) / T(h * kGamma);
          Kp[st] = (zpT - bpT) / T(h * kGamma);
          if (st == 2) {
            q = zqT;
            p = zpT;
          }
        }
      }
      // Contacts: project onto the stops (the pinned state carries no parameter derivative,
      // except the full-zip stroke which depends on the geometry).
      const double qn = detail::value_of(q);
      if (mode == Mode::kRest) {
        if (qn <= 0.0) {
          q = T(0);
          p = T(0);
        } else {
          mode = Mode::kFree;
        }
      } else if (mode == Mode::kFull) {
        if (qn >= q_max) {
          q = q_max_T;
          p = T(0);
        } else {
          mode = Mode::kFree;
        }
      } else if (qn < 0.0) {
        q = T(0);
        p = T(0);
        mode = Mode::kRest;
      } else if (qn > q_max) {
        q = q_max_T;
        p = T(0);
        mode = Mode::kFull;
      }
    }
    out.q[k + 1] = q;
    out.qdot[k + 1] = p / T(m);
    out.i[k + 1] = current(k + 1, q, out.qdot[k + 1]);
  }
  return out;
}

}  // namespace hasel::identify
