// The discrepancy workflow on data in which an effect is hidden: synthetic records from the
// nominal model + one catalogue effect + noise, diagnosed with only the nominal model.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <functional>

#include "hasel/discrepancy/diagnose.hpp"
#include "hasel/identify/synthetic.hpp"
#include "hidden_effect_support.hpp"

namespace hd = hasel::discrepancy;
namespace hi = hasel::identify;
using hd::Effect;
using hd::EffectParamId;

namespace {

using namespace hidden_effect;

}  // namespace

TEST(DiscrepancyModel, NeutralEffectsReproduceTheIdentifySimulator) {
  const auto truth = hi::synthetic_truth();
  auto a = hd::synthetic_record(truth, {}, kMass, 0, 4.0, kRate, 5000, 0, 0, 1);
  const auto& t = a.column("t_s");
  const auto& v = a.column("v_V");
  const auto ref = hi::simulate_quasi_static<double>(truth, kMass, t, v);
  hd::EffectParams all_neutral;
  all_neutral.active = 0;
  const auto aug = hd::simulate_augmented<double>(truth, all_neutral, kMass, t, v);
  double worst = 0;
  for (std::size_t k = 0; k < t.size(); ++k) worst = std::max(worst, std::abs(aug.q[k] - ref.q[k]));
  EXPECT_LT(worst, 1e-9);
}

TEST(DiscrepancyModel, JetGradientMatchesFiniteDifferences) {
  const auto truth = hi::synthetic_truth();
  auto a = hd::synthetic_record(truth, {}, kMass, 0, 2.0, kRate, 5000, 0, 0, 1);
  const auto& t = a.column("t_s");
  const auto& v = a.column("v_V");
  using J = ceres::Jet<double, 2>;
  hd::EffectParamsT<J> e;
  e.enable(Effect::kChargeRetention);
  e[EffectParamId::kRetKappa] = J(0.3, 0);
  e[EffectParamId::kRetTau] = J(0.5, 1);
  const auto tj = hd::simulate_augmented<J>(truth.cast<J>(), e, kMass, t, v);
  auto f = [&](double kappa, double tau) {
    hd::EffectParams d;
    d.enable(Effect::kChargeRetention);
    d[EffectParamId::kRetKappa] = kappa;
    d[EffectParamId::kRetTau] = tau;
    return hd::simulate_augmented<double>(truth, d, kMass, t, v).q;
  };
  const auto qp = f(0.3 + 1e-6, 0.5), qm = f(0.3 - 1e-6, 0.5);
  const auto tp = f(0.3, 0.5 + 1e-6), tm = f(0.3, 0.5 - 1e-6);
  double worst = 0, scale = 0;
  for (std::size_t k = 0; k < t.size(); ++k) {
    worst = std::max(worst, std::abs(tj.q[k].v[0] - (qp[k] - qm[k]) / 2e-6));
    worst = std::max(worst, std::abs(tj.q[k].v[1] - (tp[k] - tm[k]) / 2e-6));
    scale = std::max(scale, std::abs(tj.q[k].v[0]));
  }
  EXPECT_LT(worst, 1e-4 * scale);
}

TEST(DiscrepancyDiagnose, NoEffectIsNoDiscrepancy) {
  const auto r = run_case({});
  EXPECT_EQ(r.d.verdict, "no_discrepancy");
}

TEST(DiscrepancyDiagnose, NoEffectWithVoltageKinksOffTheSampleGridIsNoDiscrepancy) {
  // A staircase at 250 Hz whose 80 ms ramps start and end between samples: the model sees the
  // linear interpolation of the sampled V, so the residuals carry structure (Ljung-Box, corr
  // with dV/dt, loop area flag it) but no excess over the noise, and no candidate explains it.
  CaseOptions c;
  c.fit_profile = 3;
  c.hold_profile = 4;
  c.fit_s = 8;
  c.hold_s = 5;
  c.rate_Hz = 250;
  c.mass_kg = 0.1;
  c.volts = 4000;
  c.q_noise_m = 0.6e-6;
  c.i_noise_A = 1e-6;
  c.seed = 300;
  const auto r = run_case({}, c);
  EXPECT_EQ(r.d.verdict, "no_discrepancy");
  bool flagged = false;
  for (const auto& R : r.d.experiments) flagged = flagged || !R.noise_failures.empty();
  EXPECT_TRUE(flagged) << "the case no longer exercises structure below the noise";
  bool noted = false;
  for (const auto& n : r.d.notes)
    noted = noted || n.find("below the noise level") != std::string::npos;
  EXPECT_TRUE(noted);
}

TEST(DiscrepancyDiagnose, InventedEffectIsNotMisnamed) {
  // A 1.3 Hz table vibration on the laser reading: outside the catalogue.
  CaseOptions c;
  c.tamper = [](hasel::io::Experiment& e) {
    auto& q = e.column("q_m");
    const auto& t = e.column("t_s");
    for (std::size_t k = 0; k < q.size(); ++k) q[k] += 15e-6 * std::sin(2 * M_PI * 1.3 * t[k]);
  };
  const auto r = run_case({}, c);
  EXPECT_NE(r.d.verdict, "named");
  EXPECT_NE(r.d.verdict, "no_discrepancy");
}

TEST(DiscrepancyDiagnose, LoadMassError) {
  expect_named(run_case(with(Effect::kLoadMassError, {{EffectParamId::kMassScale, 1.2}})),
               Effect::kLoadMassError, {{EffectParamId::kMassScale, 1.2}});
}
TEST(DiscrepancyDiagnose, SensorDelay) {
  expect_named(run_case(with(Effect::kSensorDelay, {{EffectParamId::kDelay, 0.004}})),
               Effect::kSensorDelay, {{EffectParamId::kDelay, 0.004}});
}
TEST(DiscrepancyDiagnose, Leakage) {
  expect_named(run_case(with(Effect::kLeakage, {{EffectParamId::kLeakG, 4e-9}})), Effect::kLeakage,
               {{EffectParamId::kLeakG, 4e-9}});
}
TEST(DiscrepancyDiagnose, ChargeRetention) {
  const std::vector<std::pair<EffectParamId, double>> v{{EffectParamId::kRetKappa, 0.3},
                                                        {EffectParamId::kRetTau, 1.0}};
  expect_named(run_case(with(Effect::kChargeRetention, v)), Effect::kChargeRetention, v);
}
TEST(DiscrepancyDiagnose, ZippingThreshold) {
  expect_named(run_case(with(Effect::kZippingThreshold, {{EffectParamId::kVOn, 1200.0}})),
               Effect::kZippingThreshold, {{EffectParamId::kVOn, 1200.0}});
}
TEST(DiscrepancyDiagnose, ViscoelasticCreep) {
  const std::vector<std::pair<EffectParamId, double>> v{{EffectParamId::kCreepK, 200.0},
                                                        {EffectParamId::kCreepTau, 1.0}};
  expect_named(run_case(with(Effect::kViscoelasticCreep, v)), Effect::kViscoelasticCreep, v);
}
TEST(DiscrepancyDiagnose, CoulombFriction) {
  expect_named(run_case(with(Effect::kCoulombFriction, {{EffectParamId::kCoulombF, 0.1}})),
               Effect::kCoulombFriction, {{EffectParamId::kCoulombF, 0.1}});
}

TEST(DiscrepancyReport, WritesJsonMarkdownAndSvg) {
  // Two candidates only: this case checks the files, the naming is checked above.
  CaseOptions c;
  c.candidates = {Effect::kLeakage, Effect::kSensorDelay};
  const auto r = run_case(with(Effect::kLeakage, {{EffectParamId::kLeakG, 4e-9}}), c);
  ASSERT_EQ(r.d.verdict, "named");
  const auto dir = std::filesystem::temp_directory_path() / "hasel_discrepancy_report_test";
  hasel::model::ModelFile mf;
  mf.params = hi::synthetic_truth();
  hd::write_report(mf, r.d, dir.string());
  EXPECT_TRUE(std::filesystem::exists(dir / "report.json"));
  EXPECT_TRUE(std::filesystem::exists(dir / "report.md"));
  EXPECT_TRUE(std::filesystem::exists(dir / "augmented_model.json"));
  const auto m = hasel::model::load_model_file((dir / "augmented_model.json").string());
  EXPECT_EQ(m.effects.size(), 1u);
  std::filesystem::remove_all(dir);
}

TEST(DiscrepancyDiagnose, TwoEffectsFoundInTwoRounds) {
  // Leakage (current only) and creep (stroke only), hidden together; candidates restricted to
  // three (with the confusable charge_retention) to keep the suite short.
  hd::EffectParams eff = with(Effect::kLeakage, {{EffectParamId::kLeakG, 4e-9}});
  eff.enable(Effect::kViscoelasticCreep);
  eff[EffectParamId::kCreepK] = 200.0;
  eff[EffectParamId::kCreepTau] = 1.0;
  CaseOptions c;
  c.candidates = {Effect::kLeakage, Effect::kViscoelasticCreep, Effect::kChargeRetention};
  const auto r = run_case(eff, c);
  ASSERT_EQ(r.d.verdict, "named") << r.d.suggestion;
  ASSERT_EQ(r.d.effects.size(), 2u);
  EXPECT_TRUE(r.d.effect_params.on(Effect::kLeakage));
  EXPECT_TRUE(r.d.effect_params.on(Effect::kViscoelasticCreep));
  EXPECT_NEAR(r.d.effect_params[EffectParamId::kLeakG], 4e-9, 0.4e-9);
  EXPECT_NEAR(r.d.effect_params[EffectParamId::kCreepK], 200.0, 20.0);
  EXPECT_NEAR(r.d.effect_params[EffectParamId::kCreepTau], 1.0, 0.1);
}
