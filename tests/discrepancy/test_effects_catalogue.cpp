// The two catalogue effects added last (amplifier_current_limit, hysteresis): their quasi-static
// model (neutral limit, exact Jet gradients) and the workflow on data in which each is hidden.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "hasel/discrepancy/diagnose.hpp"
#include "hasel/identify/synthetic.hpp"

namespace hd = hasel::discrepancy;
namespace hi = hasel::identify;
using hd::Effect;
using hd::EffectParamId;

namespace {

constexpr double kQNoise = 1e-6, kINoise = 2e-6, kRate = 200.0, kMass = 0.2;

hd::EffectParams with(Effect e, std::vector<std::pair<EffectParamId, double>> v) {
  hd::EffectParams p;
  p.enable(e);
  for (auto [id, x] : v) p[id] = x;
  return p;
}

struct Run {
  hd::Diagnosis d;
  std::vector<hi::PreparedExperiment> fit, hold;
};

Run run_case(const hd::EffectParams& eff, bool use_current = true) {
  const auto truth = hi::synthetic_truth();
  auto a = hd::synthetic_record(truth, eff, kMass, 0, 10.0, kRate, 5000, kQNoise, kINoise, 11);
  auto b = hd::synthetic_record(truth, eff, kMass, 1, 6.0, kRate, 5000, kQNoise, kINoise, 12);
  hi::PrepareOptions po;
  po.target_rate_Hz = 0;
  Run r;
  r.fit.push_back(hi::prepare_experiment(a, po));
  r.hold.push_back(hi::prepare_experiment(b, po));
  hasel::model::ModelFile mf;
  mf.params = truth;
  hd::DiagnoseOptions o;
  o.num_threads = 1;  // ctest runs the cases in parallel
  o.use_current = use_current;
  o.progress = [](const std::string& s) { std::printf("%s\n", s.c_str()); };
  r.d = hd::diagnose(mf, r.fit, r.hold, o);
  return r;
}

void expect_named(const Run& r, Effect e, const std::vector<std::pair<EffectParamId, double>>& truth) {
  ASSERT_EQ(r.d.verdict, "named") << r.d.suggestion;
  ASSERT_EQ(r.d.effects.size(), 1u);
  EXPECT_EQ(r.d.effects[0], hd::effect_name(e));
  for (auto [id, v] : truth) {
    const double est = r.d.effect_params[id], sig = r.d.effect_sigma[id];
    std::printf("parameter %d: truth %.6g estimate %.6g +- %.3g\n", static_cast<int>(id), v, est, sig);
    EXPECT_NEAR(est, v, std::max(4 * sig, 0.1 * std::abs(v)));
  }
  for (const auto& R : r.d.experiments) {
    std::printf("%s%s: fit q %.2f -> %.2f (ceiling %.2f), i %.2f -> %.2f (ceiling %.2f)\n", R.source.c_str(),
                R.holdout ? " [held out]" : "", R.nominal.fit_q, R.augmented.fit_q, R.nominal.ceiling_q,
                R.nominal.fit_i, R.augmented.fit_i, R.nominal.ceiling_i);
    EXPECT_GT(R.augmented.fit_q, R.nominal.ceiling_q - 3.0) << R.source;
    EXPECT_GE(R.augmented.fit_q, R.nominal.fit_q - 0.05) << R.source;
  }
  hasel::model::ModelFile mf;
  mf.params = hi::synthetic_truth();
  const auto aug = hd::augmented_model(mf, r.d);
  ASSERT_EQ(aug.effects.size(), 1u);
  EXPECT_EQ(aug.effects[0]["type"], hd::effect_name(e));
  const auto back = hd::effects_from_json(aug.effects);
  EXPECT_TRUE(back.on(e));
  for (auto [id, v] : truth) EXPECT_DOUBLE_EQ(back[id], r.d.effect_params[id]);
}

}  // namespace

TEST(EffectsCatalogue, NamesAndBoundsAreTheModelSpecs) {
  ASSERT_EQ(hd::catalogue().size(), static_cast<std::size_t>(hd::kNumEffects));
  for (const auto& c : hd::catalogue()) {
    const auto& s = hasel::model::effect_spec(c.effect);
    EXPECT_EQ(c.name, s.name);
    ASSERT_EQ(c.params.size(), s.params.size()) << c.name;
    for (std::size_t k = 0; k < c.params.size(); ++k) {
      EXPECT_EQ(c.params[k].name, s.params[k].key);
      EXPECT_EQ(c.params[k].lower, s.params[k].lower);
      EXPECT_EQ(c.params[k].upper, s.params[k].upper);
      for (double x : c.params[k].starts) {
        EXPECT_GE(x, s.params[k].lower);
        EXPECT_LE(x, s.params[k].upper);
      }
    }
    EXPECT_NE(hd::discriminating_experiment(c.effect, Effect::kLeakage).find(c.name), std::string::npos);
  }
}

TEST(EffectsCatalogue, ModelFileRoundTripAndBoundsChecks) {
  hd::EffectParams p = with(Effect::kAmplifierCurrentLimit, {{EffectParamId::kIMax, 5e-5}});
  p.enable(Effect::kHysteresis);
  p[EffectParamId::kHystF] = 0.05;
  p[EffectParamId::kHystX] = 5e-5;
  nlohmann::json arr = nlohmann::json::array();
  arr.push_back(hd::effect_to_json(Effect::kAmplifierCurrentLimit, p));
  arr.push_back(hd::effect_to_json(Effect::kHysteresis, p));
  const auto back = hasel::model::parse_effects(arr, "m.json");
  EXPECT_TRUE(back.on(Effect::kAmplifierCurrentLimit));
  EXPECT_TRUE(back.on(Effect::kHysteresis));
  EXPECT_EQ(back[EffectParamId::kIMax], 5e-5);
  EXPECT_EQ(back[EffectParamId::kHystX], 5e-5);
  arr[1]["parameters"]["x_h_m"] = 1.0;  // above 1e-2
  EXPECT_THROW(hasel::model::parse_effects(arr, "m.json"), std::invalid_argument);
  arr[1]["type"] = "backlash";
  try {
    hasel::model::parse_effects(arr, "m.json");
    FAIL();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("m.json: effects[1]"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("hysteresis"), std::string::npos) << e.what();
  }
}

TEST(EffectsDiagnose, AmplifierCurrentLimit) {
  const std::vector<std::pair<EffectParamId, double>> v{{EffectParamId::kIMax, 40e-6}};
  expect_named(run_case(with(Effect::kAmplifierCurrentLimit, v)), Effect::kAmplifierCurrentLimit, v);
}

TEST(EffectsDiagnose, Hysteresis) {
  const std::vector<std::pair<EffectParamId, double>> v{{EffectParamId::kHystF, 0.05},
                                                        {EffectParamId::kHystX, 5e-5}};
  expect_named(run_case(with(Effect::kHysteresis, v)), Effect::kHysteresis, v);
}
