// Energy function and dynamics, eqs. (12)-(15): gradients against finite differences, the
// AD Jacobian against finite differences, and the pointwise power balance.
#include <ceres/jet.h>
#include <gtest/gtest.h>

#include <cmath>

#include "hasel/model/hasel_model.hpp"
#include "hasel/model/model_file.hpp"

namespace hasel::model {
namespace {

std::vector<State> sample_states(const HaselModel& m) {
  std::vector<State> xs;
  const double qmax = m.full_zip_stroke();
  for (double f : {0.05, 0.3, 0.6, 0.9})
    for (double p : {-0.01, 0.0, 0.004})
      for (double Q : {0.0, 1e-6, 4e-6}) xs.push_back({f * qmax, p, Q});
  return xs;
}

TEST(Energy, GradientOfHMatchesFiniteDifferences) {
  const HaselModel m(default_rig_params(), 0.2);
  for (const auto& x : sample_states(m)) {
    const auto e = m.gradient(x);
    const double hq = 1e-9, hp = 1e-9, hQ = 1e-13;
    const double dq =
        (m.hamiltonian({x.q + hq, x.p, x.Q}) - m.hamiltonian({x.q - hq, x.p, x.Q})) / (2 * hq);
    const double dp =
        (m.hamiltonian({x.q, x.p + hp, x.Q}) - m.hamiltonian({x.q, x.p - hp, x.Q})) / (2 * hp);
    const double dQ =
        (m.hamiltonian({x.q, x.p, x.Q + hQ}) - m.hamiltonian({x.q, x.p, x.Q - hQ})) / (2 * hQ);
    EXPECT_NEAR(e.q, dq, 1e-5 * (std::abs(dq) + 1e-3));
    EXPECT_NEAR(e.p, dp, 1e-6 * (std::abs(dp) + 1e-6));
    EXPECT_NEAR(e.Q, dQ, 1e-5 * (std::abs(dQ) + 1.0));
  }
}

TEST(Energy, JetJacobianOfDynamicsMatchesFiniteDifferences) {
  using J = ceres::Jet<double, 3>;
  const ModelParams p = default_rig_params();
  const HaselModel m(p, 0.2);
  const HaselModelT<J> mj(p.cast<J>(), J(0.2));
  const double V = 4000;
  for (const auto& x : sample_states(m)) {
    const StateT<J> xj{J(x.q, 0), J(x.p, 1), J(x.Q, 2)};
    const auto dj = mj.dynamics(xj, J(V));
    const double steps[3] = {1e-9, 1e-9, 1e-14};
    for (int c = 0; c < 3; ++c) {
      State a = x, b = x;
      (c == 0 ? a.q : c == 1 ? a.p : a.Q) += steps[c];
      (c == 0 ? b.q : c == 1 ? b.p : b.Q) -= steps[c];
      const auto fa = m.dynamics(a, V), fb = m.dynamics(b, V);
      const double col[3] = {(fa.q - fb.q) / (2 * steps[c]), (fa.p - fb.p) / (2 * steps[c]),
                             (fa.Q - fb.Q) / (2 * steps[c])};
      const J* rows[3] = {&dj.q, &dj.p, &dj.Q};
      for (int r = 0; r < 3; ++r)
        EXPECT_NEAR(rows[r]->v[c], col[r], 1e-4 * std::abs(col[r]) + 1e-9)
            << "row " << r << " col " << c << " q=" << x.q;
    }
  }
}

TEST(Energy, PowerBalanceOfEq15HoldsPointwise) {
  // dH/dt = grad H . xdot = V i - b qdot^2 - r i^2 with i the terminal current.
  const HaselModel m(default_rig_params(), 0.2);
  for (const auto& x : sample_states(m)) {
    for (double V : {0.0, 3000.0, 7000.0}) {
      const auto e = m.gradient(x);
      const auto d = m.dynamics(x, V);
      const double dH = e.q * d.q + e.p * d.p + e.Q * d.Q;
      const double i = m.terminal_current(x, V);
      const double b = m.stroke_terms(x.q).b;
      const double rhs = V * i - b * d.q * d.q - m.params().r_ohm * i * i;
      EXPECT_NEAR(dH, rhs, 1e-9 * (std::abs(V * i) + std::abs(rhs) + 1e-9));
      // The passive output y = Q/(rC) is not the terminal current (README, "Outputs").
      EXPECT_NEAR(m.passive_output(x), e.Q / m.params().r_ohm, 1e-15);
    }
  }
}

TEST(Energy, DissipationIsNonNegativeAndRestIsEquilibriumAtZeroVolts) {
  const ModelParams p = default_rig_params();
  for (double mass : {0.1, 0.15, 0.2, 0.25, 0.3}) {
    const HaselModel m(p, mass);
    for (int k = 0; k <= 20; ++k) EXPECT_GE(m.stroke_terms(m.full_zip_stroke() * k / 20.0).b, 0.0);
    // At q = 0, V = 0 the net force -dH/dq must not lift the load off the rest stop.
    EXPECT_GE(m.gradient(State{0, 0, 0}).q, 0.0) << "mass " << mass;
  }
}

}  // namespace
}  // namespace hasel::model
