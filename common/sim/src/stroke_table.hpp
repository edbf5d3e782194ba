// The stroke terms of the model that the right-hand sides read (C, dC/dq, dH_s/dq, b: they
// depend on q alone, hasel_model.hpp) on a uniform grid over [0, q_max], interpolated by cubic
// Hermite polynomials from the values and q-derivatives at the knots (internal).
//
// Why: one evaluation of HaselModel::stroke_terms solves the pouch geometry (eq. 5 inverse)
// iteratively and costs ~0.65 us; the one-step integrator of the plant tick evaluates the
// right-hand side 6 times per step. The interpolant costs a few ns. The knots are computed
// on first use (a Jet<1> evaluation of the model each), so only the cells the trajectory
// visits are paid for; they depend on the load mass (xi_j(m), eq. 33): set_mass clears them.
//
// Accuracy: cubic Hermite on a grid of h_q = q_max / kCells has an error of h_q^4 f''''/384;
// with kCells = 4096 (h_q ~ 5 um on the default rig) the terms agree with the model to ~1e-10
// relative (tests/sim: StrokeTable*). Outside [0, q_max] (stages of a step across a stop)
// the model is evaluated directly.
#pragma once

#include <ceres/jet.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <vector>

#include "hasel/model/hasel_model.hpp"

namespace hasel::sim::detail {

/// The q-dependent terms the right-hand sides read (the fields of model::StrokeTerms).
template <typename T>
struct TermsT {
  T C, dC_dq, dHs_dq, b;
};

inline double scalar_part(double x) { return x; }
template <int N>
double scalar_part(const ceres::Jet<double, N>& x) {
  return x.a;
}

class StrokeTable {
 public:
  static constexpr int kCells = 4096;

  StrokeTable(const model::ModelParams& p, double mass_kg, double q_max)
      : model_(p.cast<J1>(), J1(mass_kg)), q_max_(q_max), hq_(q_max / kCells), knots_(kCells + 1) {}

  void set_mass(double mass_kg) {
    model_.set_mass(J1(mass_kg));
    for (auto& k : knots_) k.ready = false;
  }

  /// The terms at q (T = double, or a Jet whose derivative part is carried through).
  template <typename T>
  TermsT<T> eval(const T& q) {
    const double qd = scalar_part(q);
    if (!(qd >= 0.0) || !(qd < q_max_)) {  // outside the grid: the model itself
      const Knot k = compute(qd);
      const T dq = q - T(qd);  // zero value, q's derivative part
      return {T(k.v[0]) + T(k.d[0]) * dq, T(k.v[1]) + T(k.d[1]) * dq, T(k.v[2]) + T(k.d[2]) * dq,
              T(k.v[3]) + T(k.d[3]) * dq};
    }
    const int c = std::min(static_cast<int>(qd / hq_), kCells - 1);
    const Knot& k0 = knot(c);
    const Knot& k1 = knot(c + 1);
    const T s = (q - T(c * hq_)) / T(hq_);
    const T s2 = s * s;
    const T u = T(1) - s;
    const T u2 = u * u;
    // Hermite basis: h00 = (1 + 2s)(1 - s)^2, h10 = s(1 - s)^2, h01 = s^2(3 - 2s), h11 = s^2(s -
    // 1).
    const T h00 = (T(1) + T(2) * s) * u2, h10 = s * u2 * T(hq_), h01 = s2 * (T(3) - T(2) * s),
            h11 = -s2 * u * T(hq_);
    std::array<T, kTerms> f;
    for (int j = 0; j < kTerms; ++j)
      f[j] = h00 * T(k0.v[j]) + h10 * T(k0.d[j]) + h01 * T(k1.v[j]) + h11 * T(k1.d[j]);
    return {f[0], f[1], f[2], f[3]};
  }

 private:
  using J1 = ceres::Jet<double, 1>;
  static constexpr int kTerms = 4;
  struct Knot {
    double v[kTerms], d[kTerms];  // C, dC/dq, dH_s/dq, b and their q-derivatives
    bool ready = false;
  };

  Knot compute(double q) const {
    const auto s = model_.stroke_terms(J1(q, 0));
    const J1* f[kTerms] = {&s.C, &s.dC_dq, &s.dHs_dq, &s.b};
    Knot k;
    for (int j = 0; j < kTerms; ++j) {
      k.v[j] = f[j]->a;
      k.d[j] = f[j]->v[0];
    }
    k.ready = true;
    return k;
  }

  const Knot& knot(int i) {
    Knot& k = knots_[static_cast<std::size_t>(i)];
    if (!k.ready) k = compute(i * hq_);
    return k;
  }

  model::HaselModelT<J1> model_;
  double q_max_, hq_;
  std::vector<Knot> knots_;
};

}  // namespace hasel::sim::detail
