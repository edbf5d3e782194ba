// The two catalogue effects added last (amplifier_current_limit, hysteresis): their quasi-static
// model (neutral limit, exact Jet gradients) and the workflow on data in which each is hidden.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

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
    EXPECT_NE(hd::discriminating_experiment(c.effect, Effect::kLeakage).find(c.name),
              std::string::npos);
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
  expect_named(run_case(with(Effect::kAmplifierCurrentLimit, v)), Effect::kAmplifierCurrentLimit,
               v);
}

TEST(EffectsDiagnose, Hysteresis) {
  const std::vector<std::pair<EffectParamId, double>> v{{EffectParamId::kHystF, 0.05},
                                                        {EffectParamId::kHystX, 5e-5}};
  expect_named(run_case(with(Effect::kHysteresis, v)), Effect::kHysteresis, v);
}
