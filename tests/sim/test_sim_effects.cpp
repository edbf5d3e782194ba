// The CVODE simulator with model effects (hasel/model/effects.hpp): neutral values reproduce the
// nominal path, the energy balance of eq. (15) closes with every effect's storage and
// dissipation booked, the sensor delay and the mass error act as defined, model files load.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "hasel/model/effects.hpp"
#include "hasel/model/model_file.hpp"
#include "hasel/sim/open_loop.hpp"
#include "hasel/sim/simulator.hpp"

namespace hasel::sim {
namespace {

using model::default_rig_params;
using model::Effect;
using model::EffectParamId;
using model::EffectParams;

EffectParams with(Effect e, std::vector<std::pair<EffectParamId, double>> v) {
  EffectParams p;
  p.enable(e);
  for (auto [id, x] : v) p[id] = x;
  return p;
}

// The input of the nominal energy test: a ramp, a 3 Hz sine, a step (clear of the stops).
PiecewiseLinear varying_input() {
  PiecewiseLinear v = ramp_input(0, 4500, 0.0, 0.05, 0.3);
  v.append_shifted(sine_input(4500, 1500, 3.0, 1.0));
  v.append_shifted(ramp_input(4500, 6500, 0.0, 0.02, 0.3));
  v.append_shifted(ramp_input(6500, 0, 0.0, 0.05, 0.6));
  return v;
}

struct Case {
  const char* name;
  EffectParams e;
  bool dissipative;
};

std::vector<Case> cases() {
  using E = EffectParamId;
  EffectParams all = with(Effect::kChargeRetention, {{E::kRetKappa, 0.3}, {E::kRetTau, 0.2}});
  for (auto [e, id, x] : std::vector<std::tuple<Effect, EffectParamId, double>>{
           {Effect::kLeakage, E::kLeakG, 4e-9},
           {Effect::kViscoelasticCreep, E::kCreepK, 200},
           {Effect::kCoulombFriction, E::kCoulombF, 0.05},
           {Effect::kHysteresis, E::kHystF, 0.05},
           {Effect::kAmplifierCurrentLimit, E::kIMax, 5e-5},
           {Effect::kZippingThreshold, E::kVOn, 1200}}) {
    all.enable(e);
    all[id] = x;
  }
  all[E::kCreepTau] = 0.5;
  all[E::kHystX] = 5e-5;
  return {
      {"leakage", with(Effect::kLeakage, {{E::kLeakG, 4e-9}}), true},
      {"charge_retention", with(Effect::kChargeRetention, {{E::kRetKappa, 0.3}, {E::kRetTau, 0.2}}),
       true},
      {"zipping_threshold", with(Effect::kZippingThreshold, {{E::kVOn, 1200}}), false},
      {"viscoelastic_creep",
       with(Effect::kViscoelasticCreep, {{E::kCreepK, 200}, {E::kCreepTau, 0.5}}), true},
      {"coulomb_friction", with(Effect::kCoulombFriction, {{E::kCoulombF, 0.05}}), true},
      {"amplifier_current_limit", with(Effect::kAmplifierCurrentLimit, {{E::kIMax, 5e-5}}), false},
      {"hysteresis", with(Effect::kHysteresis, {{E::kHystF, 0.05}, {E::kHystX, 5e-5}}), true},
      {"load_mass_error", with(Effect::kLoadMassError, {{E::kMassScale, 1.2}}), false},
      {"all of them", all, true},
  };
}

TEST(SimulatorEffects, NeutralValuesReproduceTheNominalPath) {
  using E = EffectParamId;
  EffectParams e;
  for (auto x : {Effect::kLeakage, Effect::kChargeRetention, Effect::kViscoelasticCreep,
                 Effect::kCoulombFriction, Effect::kHysteresis, Effect::kAmplifierCurrentLimit,
                 Effect::kLoadMassError, Effect::kSensorDelay})
    e.enable(x);
  e[E::kIMax] = 1.0;  // 1 A: never reached
  const auto v = varying_input();
  const auto nom = simulate(default_rig_params(), 0.2, v, v.end_time(), 1000);
  const auto eff = simulate(default_rig_params(), e, 0.2, v, v.end_time(), 1000);
  ASSERT_EQ(nom.size(), eff.size());
  double dq = 0, di = 0, imax = 0;
  for (std::size_t k = 0; k < nom.size(); ++k) {
    dq = std::max(dq, std::abs(nom[k].q_m - eff[k].q_m));
    di = std::max(di, std::abs(nom[k].i_A - eff[k].i_A));
    imax = std::max(imax, std::abs(nom[k].i_A));
    EXPECT_EQ(eff[k].q_meas_m, eff[k].q_m);
  }
  // The same equations, but CVODE steps on a larger state (other error weights): agreement to
  // the integration tolerance.
  EXPECT_LT(dq, 1e-9);
  EXPECT_LT(di, 1e-3 * imax);
}

TEST(SimulatorEffects, EnergyBalanceOfEq15ClosesWithEveryEffect) {
  const auto v = varying_input();
  for (const auto& c : cases()) {
    EnergyAccount e;
    const auto pts = simulate(default_rig_params(), c.e, 0.2, v, v.end_time(), 1000, {}, {}, &e);
    const double dH = pts.back().H_J - pts.front().H_J;
    const double err = std::abs(dH - e.predicted_change_J());
    std::printf(
        "%-24s dH %.6g J, in %.6g, damping %.4g, resistive %.4g, effects %.4g, threshold %.4g, "
        "impact %.4g: error %.2g of |Vi| %.4g\n",
        c.name, dH, e.input_J, e.damping_J, e.resistive_J, e.effect_dissipation_J,
        e.threshold_work_J, e.impact_J, err / e.abs_input_J, e.abs_input_J);
    EXPECT_LT(err, 1e-6 * e.abs_input_J) << c.name;
    if (c.dissipative) {
      EXPECT_GT(e.effect_dissipation_J, 1e-4 * e.abs_input_J) << c.name;
    }
    EXPECT_GE(e.effect_dissipation_J, -1e-12) << c.name;
  }
}

TEST(SimulatorEffects, CurrentLimitBoundsTheTerminalCurrentOfAVoltageJump) {
  const double I = 5e-5;
  const auto v = step_input(5000, 0.05, 2.0);
  EnergyAccount e;
  const auto pts = simulate(default_rig_params(),
                            with(Effect::kAmplifierCurrentLimit, {{EffectParamId::kIMax, I}}), 0.2,
                            v, v.end_time(), 2000, {}, {}, &e);
  const auto nom = simulate(default_rig_params(), 0.2, v, v.end_time(), 2000);
  double imax = 0, inom = 0;
  for (const auto& p : pts) imax = std::max(imax, std::abs(p.i_A));
  for (const auto& p : nom) inom = std::max(inom, std::abs(p.i_A));
  EXPECT_LE(imax, I * (1 + 1e-9));
  EXPECT_GT(inom, 100 * I);                           // the nominal port sees V / r at the jump
  EXPECT_NEAR(pts.back().q_m, nom.back().q_m, 1e-7);  // the same final stroke
  // The series element dissipates (V - V_c) i: far more than r i^2 at the limit.
  EXPECT_GT(e.resistive_J, 10 * default_rig_params().r_ohm * I * I * 0.05);
}

TEST(SimulatorEffects, SensorDelayShiftsOnlyTheMeasuredStroke) {
  const double tau = 0.004;
  const auto v = ramp_input(0, 5000, 0.05, 0.1, 0.5);
  const auto nom = simulate(default_rig_params(), 0.2, v, v.end_time(), 1000);
  const auto d =
      simulate(default_rig_params(), with(Effect::kSensorDelay, {{EffectParamId::kDelay, tau}}),
               0.2, v, v.end_time(), 1000);
  for (std::size_t k = 10; k < nom.size(); ++k) {
    EXPECT_NEAR(d[k].q_m, nom[k].q_m, 1e-9);
    EXPECT_NEAR(d[k].q_meas_m, d[k - 4].q_m, 1e-12) << k;
  }
  const auto e = to_experiment(d);
  EXPECT_EQ(e.column("q_m")[100], d[100].q_meas_m);
  EXPECT_EQ(e.column("q_true_m")[100], d[100].q_m);
}

TEST(SimulatorEffects, LoadMassErrorScalesTheModelMass) {
  Simulator s(default_rig_params(),
              with(Effect::kLoadMassError, {{EffectParamId::kMassScale, 1.5}}), 0.2);
  EXPECT_DOUBLE_EQ(s.load_mass(), 0.3);
  s.set_load_mass(0.1);
  EXPECT_DOUBLE_EQ(s.load_mass(), 0.15);
  Simulator n(default_rig_params(), 0.3);
  s.set_load_mass(0.2);
  s.set_voltage(5000);
  n.set_voltage(5000);
  s.advance_to(1.0);
  n.advance_to(1.0);
  EXPECT_NEAR(s.state().q, n.state().q, 1e-10);
}

TEST(SimulatorEffects, LeakageCurrentIsDeliveredButNotStored) {
  const double G = 4e-9;
  Simulator s(default_rig_params(), with(Effect::kLeakage, {{EffectParamId::kLeakG, G}}), 0.2);
  s.set_voltage(5000);
  s.advance_to(2.0);
  const double q0 = s.delivered_charge(), Q0 = s.state().Q;
  s.advance_to(3.0);
  EXPECT_NEAR(s.delivered_charge() - q0, G * 5000 * 1.0, 1e-3 * G * 5000);
  EXPECT_NEAR(s.state().Q, Q0, 1e-6 * Q0);
  EXPECT_NEAR(s.sample().i_A, G * 5000, 1e-3 * G * 5000);
}

TEST(SimulatorEffects, ModelFileEffectsParse) {
  auto mf =
      model::load_model_file(std::string(HASEL_SOURCE_DIR) + "/deploy/models/default_rig.json");
  mf.effects = nlohmann::json::array();
  mf.effects.push_back(model::effect_json(
      Effect::kHysteresis,
      with(Effect::kHysteresis, {{EffectParamId::kHystF, 0.05}, {EffectParamId::kHystX, 5e-5}})));
  const auto back = model::parse_model(model::to_json(mf), "x.json");
  const auto e = model::parse_effects(back.effects, back.source);
  EXPECT_TRUE(e.on(Effect::kHysteresis));
  EXPECT_EQ(e[EffectParamId::kHystF], 0.05);
  nlohmann::json bad = back.effects;
  bad[0]["parameters"].erase("F_h_N");
  EXPECT_THROW(model::parse_effects(bad, "x.json"), std::invalid_argument);
}

}  // namespace
}  // namespace hasel::sim
