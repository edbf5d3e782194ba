// The CVODE simulator: energy balance (eq. 15), rest, contacts, agreement with an independent
// fixed-step integrator, resumable use, load changes.
#include "hasel/sim/simulator.hpp"

#include <gtest/gtest.h>

#include <cmath>

#include "hasel/model/model_file.hpp"

namespace hasel::sim {
namespace {

using model::default_rig_params;

TEST(Simulator, EnergyBalanceOfEq15AlongAVaryingVoltage) {
  // Varying input with steps, ramps and a sine, staying clear of the stops after lift-off.
  PiecewiseLinear v = ramp_input(0, 4500, 0.0, 0.05, 0.3);
  v.append_shifted(sine_input(4500, 1500, 3.0, 1.0));
  v.append_shifted(step_input(6500, 0.0, 0.3));
  EnergyAccount e;
  const auto pts = simulate(default_rig_params(), 0.2, v, v.end_time(), 1000, {}, {}, &e);
  const double dH = pts.back().H_J - pts.front().H_J;
  const double balance = e.input_J - e.damping_J - e.resistive_J - e.impact_J + e.load_change_J;
  EXPECT_GT(e.abs_input_J, 0.0);
  EXPECT_LT(std::abs(dH - balance), 1e-6 * e.abs_input_J)
      << "dH=" << dH << " balance=" << balance << " |Vi|=" << e.abs_input_J;
  // Dissipation happened in both dampers and the resistor: the balance is not trivial.
  EXPECT_GT(e.damping_J, 1e-3 * e.abs_input_J);
  EXPECT_GT(e.resistive_J, 1e-3 * e.abs_input_J);
}

TEST(Simulator, ZeroVoltsKeepsTheLoadedActuatorAtRest) {
  for (double m : {0.05, 0.2, 0.4}) {
    Simulator sim(default_rig_params(), m);
    sim.set_voltage(0.0);
    sim.advance_to(2.0);
    EXPECT_EQ(sim.state().q, 0.0) << m;
    EXPECT_EQ(sim.state().p, 0.0) << m;
    EXPECT_EQ(sim.contact(), Contact::kRest);
  }
}

TEST(Simulator, StaticEquilibriumSatisfiesForceBalanceAndQEqualsCV) {
  const auto p = default_rig_params();
  for (double V : {3000.0, 5000.0, 7000.0}) {
    Simulator sim(p, 0.2);
    sim.set_voltage(V);
    sim.advance_to(6.0);
    const auto x = sim.state();
    const auto& m = sim.model();
    EXPECT_EQ(sim.contact(), Contact::kNone);
    const double scale = m.mass() * p.g_m_per_s2;
    EXPECT_LT(std::abs(m.gradient(x).q), 1e-6 * scale) << V;    // dH/dq = 0
    EXPECT_NEAR(x.Q, m.capacitance(x.q) * V, 1e-7 * x.Q) << V;  // Q = C(q) V
    EXPECT_LT(std::abs(x.p), 1e-8);
  }
}

// Classic RK4 on eq. (14), independent of CVODE, with the same rest-stop rule.
model::State rk4(const model::HaselModel& m, double V, double T, double dt) {
  model::State x{};
  auto f = [&](const model::State& s) { return m.dynamics(s, V); };
  for (double t = 0; t < T - 1e-15; t += dt) {
    auto add = [](const model::State& a, const model::State& d, double h) {
      return model::State{a.q + h * d.q, a.p + h * d.p, a.Q + h * d.Q};
    };
    const auto k1 = f(x), k2 = f(add(x, k1, dt / 2)), k3 = f(add(x, k2, dt / 2)),
               k4 = f(add(x, k3, dt));
    x.q += dt / 6 * (k1.q + 2 * k2.q + 2 * k3.q + k4.q);
    x.p += dt / 6 * (k1.p + 2 * k2.p + 2 * k3.p + k4.p);
    x.Q += dt / 6 * (k1.Q + 2 * k2.Q + 2 * k3.Q + k4.Q);
    if (x.q < 0) x.q = 0, x.p = std::max(x.p, 0.0);
  }
  return x;
}

TEST(Simulator, AgreesWithAnIndependentFixedStepIntegrator) {
  const auto p = default_rig_params();
  const double V = 5000, T = 0.15;
  Simulator sim(p, 0.2);
  sim.set_voltage(V);
  sim.advance_to(T);
  const auto ref = rk4(model::HaselModel(p, 0.2), V, T, 2e-7);
  const auto x = sim.state();
  EXPECT_NEAR(x.q, ref.q, 1e-6 * std::abs(ref.q) + 1e-10);
  EXPECT_NEAR(x.p, ref.p, 1e-5 * std::abs(ref.p) + 1e-9);
  EXPECT_NEAR(x.Q, ref.Q, 1e-6 * std::abs(ref.Q));
}

TEST(Simulator, ResumableStepByStepEqualsOneCall) {
  const auto p = default_rig_params();
  Simulator a(p, 0.2), b(p, 0.2);
  a.set_voltage(4000);
  b.set_voltage(4000);
  for (int k = 1; k <= 300; ++k) a.advance_to(k * 1e-3);
  b.advance_to(0.3);
  EXPECT_NEAR(a.state().q, b.state().q, 1e-7 * b.state().q);
}

TEST(Simulator, SquareLimitedPouchApproachesFullZipOnlyAsymptotically) {
  // In the default rig the diamond becomes a square before the electrodes end: dl_e/dq -> 0
  // there, so the electrostatic force vanishes and no voltage drives it onto the stop.
  const auto p = default_rig_params();
  Simulator sim(p, 0.05);
  sim.set_voltage(30000);
  sim.advance_to(1.0);
  const auto x = sim.state();
  ASSERT_TRUE(std::isfinite(x.q) && std::isfinite(x.p) && std::isfinite(x.Q));
  EXPECT_LT(x.q, sim.model().full_zip_stroke());
  EXPECT_GT(x.q, 0.9 * sim.model().full_zip_stroke());
}

TEST(Simulator, FullZipIsAContactWithoutNaN) {
  // Electrode-limited pouch: full zip is reached with a finite force, so the stop engages.
  auto p = default_rig_params();
  p.A_m2 = 9e-6;  // 2 sqrt(A) = 6 mm = L_p - L_e: the electrodes end as it becomes a square
  p.L_e_m = 0.005;
  // Springs relaxed at rest in this geometry, so gravity holds the load on the rest stop.
  p.v.phi0_m = model::rest_length_lv(p);
  p.v.phi1_m_per_kg = 0;
  p.h.phi0_m = model::pouch_geometry(p, 0.0).l_h;
  Simulator sim(p, 0.05);
  sim.set_voltage(10000);
  sim.advance_to(1.0);
  const auto x = sim.state();
  ASSERT_TRUE(std::isfinite(x.q) && std::isfinite(x.p) && std::isfinite(x.Q));
  EXPECT_EQ(sim.contact(), Contact::kFullZip);
  EXPECT_NEAR(x.q, sim.model().full_zip_stroke(), 1e-12);
  bool reported = false;
  for (const auto& ev : sim.contact_events())
    reported |= ev.contact == Contact::kFullZip && ev.entering;
  EXPECT_TRUE(reported);
  // Switching off releases the stop, returns the load to rest with an impact, no NaN.
  sim.set_voltage(0.0);
  sim.advance_to(3.0);
  EXPECT_EQ(sim.contact(), Contact::kRest);
  EXPECT_EQ(sim.state().q, 0.0);
  EXPECT_GT(sim.energy().impact_J, 0.0);
}

TEST(Simulator, EnergyBalanceStaysClosedThroughImpactsAndLoadChanges) {
  PiecewiseLinear v = step_input(6000, 0.05, 0.6);
  v.append_shifted(step_input(0, 0.0, 0.8));  // released: falls back onto the rest stop
  EnergyAccount e;
  const auto pts = simulate(default_rig_params(), 0.2, v, v.end_time(), 1000, {{0.3, 0.3}}, {}, &e);
  EXPECT_GT(e.impact_J, 0.0);
  EXPECT_NE(e.load_change_J, 0.0);
  const double dH = pts.back().H_J - pts.front().H_J;
  EXPECT_LT(std::abs(dH - e.predicted_change_J()), 1e-6 * e.abs_input_J);
}

TEST(Simulator, HeavierLoadAddedMidRunLowersTheStroke) {
  const auto p = default_rig_params();
  const auto pts = simulate(p, 0.2, step_input(5000, 0.0, 4.0), 4.0, 100, {{2.0, 0.3}});
  const double before = pts[199].q_m, after = pts.back().q_m;
  EXPECT_LT(after, before - 1e-4);
}

TEST(Simulator, RejectsBadArguments) {
  EXPECT_THROW(Simulator(default_rig_params(), 0.0), SimulatorError);
  EXPECT_THROW(Simulator(default_rig_params(), -1.0), SimulatorError);
  Simulator sim(default_rig_params(), 0.2);
  EXPECT_THROW(sim.set_voltage(NAN), SimulatorError);
  EXPECT_THROW(sim.set_load_mass(0.0), SimulatorError);
  sim.advance_to(0.1);
  EXPECT_THROW(sim.advance_to(0.05), SimulatorError);
}

}  // namespace
}  // namespace hasel::sim

namespace hasel::sim {
namespace {
TEST(Simulator, InputKinkAfterRestingPinnedDoesNotFail) {
  // Regression: resting pinned on the stop let steps grow until the ramp's kink failed CVODE's
  // error test at hmin (found by the identification work).
  const auto pts =
      simulate(model::default_rig_params(), 0.2, ramp_input(0, 5000, 0.1, 1.0, 2.0), 2.0, 1000);
  EXPECT_GT(pts.back().q_m, 1e-3);
}
}  // namespace
}  // namespace hasel::sim
