// The plant simulator node running an augmented model (the model file's effects): the rig it
// simulates differs from the nominal one as each effect predicts. No DDS.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "plant_simulator_node.hpp"

using namespace hasel;
using namespace hasel::services;
using model::Effect;
using model::EffectParamId;

namespace {
constexpr int64_t kT = 1000000;  // 1 ms

PlantSimulatorConfig quiet() {
  PlantSimulatorConfig cfg;
  cfg.sensors.q_noise_m = 0;
  cfg.sensors.i_noise_A = 0;
  cfg.sensors.v_noise_V = 0;
  return cfg;
}

/// Runs a DAC step to `dac_V` for n ticks and returns every output.
std::vector<PlantSimulatorNode::Output> run(const PlantSimulatorConfig& cfg, double dac_V,
                                            uint64_t n) {
  PlantSimulatorNode p(cfg);
  std::vector<PlantSimulatorNode::Output> out;
  out.push_back(p.step(0, 0));
  msg::DacCommand d{};
  d.dac_V = dac_V;
  for (uint64_t k = 1; k <= n; ++k) {
    p.on_dac(d);
    out.push_back(p.step(k, static_cast<int64_t>(k) * kT));
  }
  return out;
}
}  // namespace

TEST(PlantSimulatorNodeEffects, AmplifierCurrentLimitSlowsTheRiseAndClipsTheCurrent) {
  const double I = 2e-5;
  auto cfg = quiet();
  const auto nom = run(cfg, 5.0, 1500);
  cfg.plant.effects.enable(Effect::kAmplifierCurrentLimit);
  cfg.plant.effects[EffectParamId::kIMax] = I;
  const auto lim = run(cfg, 5.0, 1500);
  double i_nom = 0, i_lim = 0;
  std::size_t k_nom = 0, k_lim = 0;  // first tick at half the final stroke
  const double half = 0.5 * nom.back().truth.q_m;
  for (std::size_t k = 0; k < nom.size(); ++k) {
    i_nom = std::max(i_nom, std::abs(nom[k].truth.i_A));
    i_lim = std::max(i_lim, std::abs(lim[k].truth.i_A));
    if (!k_nom && nom[k].truth.q_m > half) k_nom = k;
    if (!k_lim && lim[k].truth.q_m > half) k_lim = k;
  }
  std::printf("peak current %.3g A nominal, %.3g A limited; half stroke after %zu / %zu ms\n",
              i_nom, i_lim, k_nom, k_lim);
  EXPECT_LE(i_lim, I * (1 + 1e-9));
  EXPECT_GT(i_nom, 3 * I);      // the nominal amplifier (2 mA limit) charges faster
  EXPECT_GT(k_lim, k_nom + 5);  // the stroke lags while the current clips
  EXPECT_NEAR(lim.back().truth.q_m, nom.back().truth.q_m, 1e-7);  // and catches up
}

TEST(PlantSimulatorNodeEffects, LeakageShowsOnTheCurrentMonitorInAHold) {
  const double G = 4e-9;
  auto cfg = quiet();
  const auto nom = run(cfg, 5.0, 1000);
  cfg.plant.effects.enable(Effect::kLeakage);
  cfg.plant.effects[EffectParamId::kLeakG] = G;
  const auto lk = run(cfg, 5.0, 1000);
  const double lsb = 20.0 / 65536, A_per_V = Calibration{}.current_A_per_V;
  // At 1 s the stack is static: the nominal current is ~0, the leaky one G V.
  EXPECT_NEAR(lk.back().truth.i_A, G * 5000, 1e-3 * G * 5000);
  EXPECT_NEAR(nom.back().truth.i_A, 0.0, 1e-8);
  EXPECT_NEAR((lk.back().adc.current_monitor_V - nom.back().adc.current_monitor_V) * A_per_V,
              G * 5000, 2 * lsb * A_per_V);
  // No stroke signature beyond the r G V drop across the series resistance (0.16 V here).
  EXPECT_NEAR(lk.back().truth.q_m, nom.back().truth.q_m, 1e-6);
}

TEST(PlantSimulatorNodeEffects, SensorDelayDelaysOnlyTheLaser) {
  auto cfg = quiet();
  cfg.plant.rtol = 1e-9;  // tight, so that the two runs' integration errors are far below 1e-8 m
  const auto nom = run(cfg, 5.0, 100);
  cfg.plant.effects.enable(Effect::kSensorDelay);
  cfg.plant.effects[EffectParamId::kDelay] = 0.005;
  const auto d = run(cfg, 5.0, 100);
  const double lsb = 20.0 / 65536;
  for (std::size_t k = 10; k < d.size(); ++k) {
    // The truth is untouched up to integration error: the delayed run integrates the 13-state
    // effects system, the nominal one 7 states (at the default rtol 1e-6 they were seen about
    // 1e-7 m apart), far below the laser's LSB (0.3 um).
    EXPECT_NEAR(d[k].truth.q_m, nom[k].truth.q_m, 1e-8);
    EXPECT_NEAR(d[k].adc.laser_V, nom[k - 5].adc.laser_V, 1.01 * lsb) << k;
  }
}
