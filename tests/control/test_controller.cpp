#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "hasel/control/controller.hpp"
#include "hasel/model/model_file.hpp"

using namespace hasel;
using namespace hasel::control;

namespace {
ControllerConfig ia_config(IntegralForm form) {
  ControllerConfig c;
  c.integral_action = true;
  c.integral_form = form;
  c.gains.Ki_ohm_per_F = 3.2e8;
  return c;
}
RefSample at(double q) {
  RefSample r;
  r.q_m = q;
  return r;
}
}  // namespace

TEST(IdaPbc, AtTheModelEquilibriumItCommandsTheStaticVoltage) {
  const auto p = model::default_rig_params();
  IdaPbcController c(p, ControllerConfig{});
  const model::HaselModel m(p, 0.2);
  for (double q : {0.5e-3, 2e-3, 5e-3}) {
    double Qs, Vs;
    c.equilibrium(at(q), &Qs, &Vs);
    EXPECT_NEAR(Vs * Vs, m.static_voltage_squared(q), 1e-9 * Vs * Vs);
    EXPECT_NEAR(Qs, m.capacitance(q) * Vs, 1e-12 * Qs);
    // dH/dq = 0 at (q*, 0, Q*): the definition of the equilibrium charge.
    EXPECT_NEAR(m.gradient({q, 0, Qs}).q, 0.0, 1e-9);
    ControlInput in;
    in.q_m = q;
    in.Q_C = Qs;
    in.ref = in.ref_lead = at(q);
    EXPECT_NEAR(c.step(in).v_cmd_V, Vs, 1e-6 * Vs);
  }
}

TEST(IdaPbc, PositionAndVelocityErrorsPushTheRightWay) {
  const auto p = model::default_rig_params();
  IdaPbcController c(p, ControllerConfig{});
  double Qs, Vs;
  c.equilibrium(at(2e-3), &Qs, &Vs);
  ControlInput in;
  in.ref = in.ref_lead = at(2e-3);
  in.q_m = 1.9e-3;  // below the reference: contract more -> more voltage
  in.Q_C = model::HaselModel(p, 0.2).capacitance(in.q_m) * Vs;
  EXPECT_GT(c.step(in).v_cmd_V, Vs);
  in.q_m = 2e-3;
  in.Q_C = Qs;
  in.p_kgmps = 0.2 * 5e-3;  // moving up: damping takes voltage off
  EXPECT_LT(c.step(in).v_cmd_V, Vs);
}

TEST(IdaPbc, NonFiniteOrAbsurdInputsGiveAFiniteInRangeCommand) {
  const auto p = model::default_rig_params();
  IdaPbcController c(p, ia_config(IntegralForm::kCorrected));
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  const double bad[] = {nan, inf, -inf, 1e300, -1e300, 0.0};
  for (double a : bad)
    for (double b : bad)
      for (double d : bad) {
        ControlInput in;
        in.q_m = a;
        in.p_kgmps = b;
        in.Q_C = d;
        in.ref = in.ref_lead = at(a == 0.0 ? 2e-3 : a);
        const auto o = c.step(in);
        ASSERT_TRUE(std::isfinite(o.v_cmd_V));
        ASSERT_GE(o.v_cmd_V, 0.0);
        ASSERT_LE(o.v_cmd_V, 10000.0);
        ASSERT_TRUE(std::isfinite(c.integral_state()));
      }
}

// The printed (31)-(32) with K_i > 0: for a persistent position error below the reference
// (a heavier load than the model), the IA term must raise the voltage over time. The corrected
// form does; the as-printed one lowers it. Charge follows the voltage (Q = C V each period) as on
// the rig, the stroke is held.
TEST(IntegralAction, CorrectedFormRaisesTheVoltageForAPersistentSagAndThePrintDoesNot) {
  const auto p = model::default_rig_params();
  const model::HaselModel m(p, 0.2);
  const double q_ref = 2e-3, q = 1.95e-3;
  double drift[2];
  for (int k = 0; k < 2; ++k) {
    IdaPbcController c(p, ia_config(k == 0 ? IntegralForm::kCorrected : IntegralForm::kAsPrinted));
    double Qs, Vs;
    c.equilibrium(at(q_ref), &Qs, &Vs);
    ControlInput in;
    in.q_m = q;
    in.ref = in.ref_lead = at(q_ref);
    double v = Vs, v_first = 0;
    for (int n = 0; n < 300; ++n) {
      in.Q_C = m.capacitance(q) * v;
      v = c.step(in).v_cmd_V;
      if (n == 5) v_first = v;
    }
    drift[k] = v - v_first;
  }
  EXPECT_GT(drift[0], 50.0) << "corrected IA must add voltage for a sag";
  EXPECT_LT(drift[1], 0.0) << "the printed sign takes voltage away (if this fails, re-check "
                              "README 'Integral action')";
}

TEST(IntegralAction, AntiWindupStopsIntegratingIntoTheLimit) {
  const auto p = model::default_rig_params();
  auto cfg = ia_config(IntegralForm::kCorrected);
  cfg.v_max_V = 3000;  // below V*(5 mm): the output saturates
  IdaPbcController c(p, cfg);
  const model::HaselModel m(p, 0.2);
  ControlInput in;
  in.q_m = 1e-3;
  in.ref = in.ref_lead = at(5e-3);
  double v = 3000;
  for (int n = 0; n < 2000; ++n) {
    in.Q_C = m.capacitance(in.q_m) * v;
    const auto o = c.step(in);
    v = o.v_cmd_V;
    ASSERT_TRUE(o.saturated);
    ASSERT_LE(v, 3000.0);
  }
  // The integral state never holds more authority than the range (|u_i| <= v range).
  EXPECT_LE(std::fabs(cfg.gains.Ki_ohm_per_F / p.r_ohm * (in.Q_C - c.integral_state())),
            3000.0 + 1e-6);
  // Back in range with the error reversed, the command leaves the limit within a few periods
  // (a wound-up integrator would hold it there for seconds).
  in.ref = in.ref_lead = at(0.5e-3);
  int n_out = -1;
  for (int n = 0; n < 50 && n_out < 0; ++n) {
    in.Q_C = m.capacitance(in.q_m) * v;
    v = c.step(in).v_cmd_V;
    if (v < 2999) n_out = n;
  }
  EXPECT_GE(n_out, 0);
  EXPECT_LT(n_out, 5);
}

TEST(IdaPbc, FeedforwardAddsTheInertialForceToTheEquilibriumCharge) {
  const auto p = model::default_rig_params();
  ControllerConfig cf;
  cf.feedforward = true;
  IdaPbcController ff(p, cf), st(p, ControllerConfig{});
  RefSample r = at(2e-3);
  r.ddq_mps2 = 1.0;  // accelerating upwards needs more force
  double Qf, Vf, Qs, Vs;
  ff.equilibrium(r, &Qf, &Vf);
  st.equilibrium(r, &Qs, &Vs);
  EXPECT_GT(Vf, Vs);
  const model::HaselModel m(p, 0.2);
  EXPECT_NEAR(-m.gradient({2e-3, 0, Qf}).q, 0.2 * 1.0, 1e-6);
}
