#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>

#include "hasel/control/tune.hpp"
#include "hasel/model/model_file.hpp"
#include "test_support.hpp"

using namespace hasel;
using namespace hasel::control;

TEST(Tune, StabilityMarginSeparatesStableFromUnstableGains) {
  const auto p = model::default_rig_params();
  auto c = load_controller_file(test::deploy("controllers/ida_pbc_ia.json")).controller;
  EXPECT_GT(stability_margin(c, p, 0.5e-3, 5e-3, 1.5), 0.0);
  // kQ C > 2 at the top of the range: the per-period charge correction overshoots and diverges.
  c.gains.kQ_per_F = 3.0 / model::HaselModel(p, 0.2).capacitance(5e-3);
  EXPECT_LT(stability_margin(c, p, 0.5e-3, 5e-3), 0.0);
}

TEST(Tune, SearchDoesNotMakeTheCostWorseAndWritesALoadableFile) {
  auto sc = load_scenario_file(test::deploy("scenarios/fig11_disturbance.json")).config;
  sc.duration_s = 3.5;  // the load step at 2 s: a short but telling case
  std::vector<TuneCase> cases{{"fig11_short", sc, 1.0}};
  auto start = load_controller_file(test::deploy("controllers/ida_pbc_ia.json"));
  start.controller.gains.Ki_ohm_per_F /= 4;  // a deliberately sluggish start
  TuneOptions opt;
  opt.max_evaluations = 6;
  TuneScore before, after;
  const auto tuned = tune(start, cases, opt, &before, &after);
  std::printf("tune: cost %.4f -> %.4f, Ki %.3g -> %.3g\n", before.cost, after.cost,
              start.controller.gains.Ki_ohm_per_F, tuned.controller.gains.Ki_ohm_per_F);
  EXPECT_LT(after.cost, before.cost);
  EXPECT_GE(after.stability_margin, 0.0);
  const auto path = (std::filesystem::temp_directory_path() / "hasel_tuned_test.json").string();
  save_controller_file(tuned, path);
  const auto back = load_controller_file(path);
  std::remove(path.c_str());
  EXPECT_DOUBLE_EQ(back.controller.gains.Ki_ohm_per_F, tuned.controller.gains.Ki_ohm_per_F);
}

TEST(Tune, RobustnessSetSpansTheBoxWithTheNoiseOnEveryPlant) {
  const auto set = robustness_set(0.2, 0.1, 2e-3, 5e-6);
  ASSERT_EQ(set.size(), 11u);
  int corners_delayed = 0;
  double m_lo = 9, m_hi = 0, k_lo = 9, k_hi = 0, d_hi = 0;
  for (const auto& v : set) {
    EXPECT_EQ(v.q_noise_m, 5e-6) << v.name;
    m_lo = std::min(m_lo, v.mass_scale);
    m_hi = std::max(m_hi, v.mass_scale);
    k_lo = std::min(k_lo, v.stiffness_scale);
    k_hi = std::max(k_hi, v.stiffness_scale);
    d_hi = std::max(d_hi, v.sensor_delay_s);
    if (v.mass_scale != 1 && v.sensor_delay_s == 2e-3) ++corners_delayed;
  }
  EXPECT_DOUBLE_EQ(m_lo, 0.8);
  EXPECT_DOUBLE_EQ(m_hi, 1.2);
  EXPECT_DOUBLE_EQ(k_lo, 0.9);
  EXPECT_DOUBLE_EQ(k_hi, 1.1);
  EXPECT_DOUBLE_EQ(d_hi, 2e-3);
  EXPECT_EQ(corners_delayed, 4);
}

TEST(Tune, VariantScalesThePlantAndAddsItsDelayToTheScenarios) {
  auto sc = load_scenario_file(test::deploy("scenarios/fig8_ramps.json")).config;
  sc.plant.mass_scale = 1.1;
  sc.plant.effects.enable(model::Effect::kSensorDelay);
  sc.plant.effects[model::EffectParamId::kDelay] = 0.5e-3;
  PlantVariant v;
  v.name = "v";
  v.mass_scale = 1.2;
  v.stiffness_scale = 0.8;
  v.sensor_delay_s = 1e-3;
  v.q_noise_m = 5e-6;
  const auto c = apply_variant(sc, v);
  EXPECT_DOUBLE_EQ(c.plant.mass_scale, 1.1 * 1.2);
  EXPECT_DOUBLE_EQ(c.plant.stiffness_scale, 0.8);
  EXPECT_DOUBLE_EQ(c.plant.effects[model::EffectParamId::kDelay], 1.5e-3);
  EXPECT_DOUBLE_EQ(c.sensors.q_noise_m, 5e-6);
  v.mass_scale = 0;
  EXPECT_THROW(apply_variant(sc, v), std::invalid_argument);
  v.mass_scale = 1;
  v.sensor_delay_s = -1e-3;
  EXPECT_THROW(apply_variant(sc, v), std::invalid_argument);
  v.sensor_delay_s = 0;
  v.q_noise_m = NAN;
  EXPECT_THROW(apply_variant(sc, v), std::invalid_argument);
}

TEST(Tune, RobustCostIsTheWorstPlantsAndEveryPlantIsRun) {
  auto sc = load_scenario_file(test::deploy("scenarios/fig10_sine_7hz.json")).config;
  sc.duration_s = 0.6;
  const auto ctl = load_controller_file(test::deploy("controllers/ida_pbc_ia.json"));
  std::vector<PlantVariant> plants(2);
  plants[0].name = "nominal";
  plants[1].name = "heavy, late";
  plants[1].mass_scale = 1.2;
  plants[1].sensor_delay_s = 2e-3;
  const auto s = evaluate(ctl, {{"sine", sc, 1.0}}, plants, 2);
  ASSERT_EQ(s.cases.size(), 2u);
  EXPECT_EQ(s.cases[0].variant, "nominal");
  EXPECT_EQ(s.cases[1].variant, "heavy, late");
  EXPECT_NE(s.cases[0].cost, s.cases[1].cost);
  EXPECT_DOUBLE_EQ(s.cost, std::max(s.cases[0].cost, s.cases[1].cost));
}

TEST(Tune, LoopMarginsAgreeWithTheClosedLoopsStability) {
  const auto p = model::default_rig_params();
  auto c = load_controller_file(test::deploy("controllers/ida_pbc_ia.json")).controller;
  const auto m = loop_margins(c, p, 0.5e-3, 5e-3);
  std::printf("ida_pbc_ia: gain %.2f dB, phase %.1f deg at %.1f Hz, delay %.3f ms\n",
              m.gain_margin_dB, m.phase_margin_deg, m.crossover_Hz, m.delay_margin_s * 1e3);
  EXPECT_TRUE(m.stable);
  EXPECT_GT(m.gain_margin_dB, 0.0);
  EXPECT_LT(m.gain_margin_dB, 40.0);
  EXPECT_GT(m.phase_margin_deg, 0.0);
  EXPECT_LT(m.phase_margin_deg, 180.0);
  EXPECT_GT(m.crossover_Hz, 0.0);
  EXPECT_GT(m.delay_margin_s, 0.0);
  // A feedback already unstable (kQ C > 2: the per-period charge correction overshoots) has
  // no margin left.
  c.gains.kQ_per_F = 3.0 / model::HaselModel(p, 0.2).capacitance(5e-3);
  const auto u = loop_margins(c, p, 0.5e-3, 5e-3);
  EXPECT_FALSE(u.stable);
  EXPECT_EQ(u.gain_margin_dB, 0.0);
  EXPECT_EQ(u.delay_margin_s, 0.0);
}
