// Shared harness of the hidden-effect tests (test_discrepancy.cpp, test_effects_catalogue.cpp):
// synthetic records from the nominal model + effects + noise (a fitting and a held-out record),
// diagnosed with only the nominal model, and the checks every named effect must pass.
#pragma once

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <functional>
#include <string>
#include <utility>
#include <vector>

#include "hasel/discrepancy/diagnose.hpp"
#include "hasel/identify/synthetic.hpp"

namespace hidden_effect {

namespace hd = hasel::discrepancy;
namespace hi = hasel::identify;

constexpr double kQNoise = 1e-6, kINoise = 2e-6, kRate = 200.0, kMass = 0.2;

struct Run {
  hd::Diagnosis d;
  std::vector<hi::PreparedExperiment> fit, hold;
};

struct CaseOptions {
  std::function<void(hasel::io::Experiment&)> tamper;  ///< applied to both records
  std::vector<hd::Effect> candidates;                  ///< empty: the whole catalogue
  bool use_current = true;
  // The records (defaults: 10 s of two trapezoids fitted, 6 s of biased sines held out).
  int fit_profile = 0, hold_profile = 1;
  double fit_s = 10.0, hold_s = 6.0, rate_Hz = kRate, mass_kg = kMass, volts = 5000;
  double q_noise_m = kQNoise, i_noise_A = kINoise;
  unsigned seed = 11;
};

inline Run run_case(const hd::EffectParams& eff, const CaseOptions& c = {}) {
  const auto truth = hi::synthetic_truth();
  auto a = hd::synthetic_record(truth, eff, c.mass_kg, c.fit_profile, c.fit_s, c.rate_Hz, c.volts,
                                c.q_noise_m, c.i_noise_A, c.seed);
  auto b = hd::synthetic_record(truth, eff, c.mass_kg, c.hold_profile, c.hold_s, c.rate_Hz, c.volts,
                                c.q_noise_m, c.i_noise_A, c.seed + 1);
  if (c.tamper) {
    c.tamper(a);
    c.tamper(b);
  }
  hi::PrepareOptions po;
  po.target_rate_Hz = 0;
  Run r;
  r.fit.push_back(hi::prepare_experiment(a, po));
  r.hold.push_back(hi::prepare_experiment(b, po));
  hasel::model::ModelFile mf;
  mf.params = truth;
  hd::DiagnoseOptions o;
  o.num_threads = 1;  // ctest runs the cases in parallel
  o.candidates = c.candidates;
  o.use_current = c.use_current;
  o.progress = [](const std::string& s) { std::printf("%s\n", s.c_str()); };
  r.d = hd::diagnose(mf, r.fit, r.hold, o);
  return r;
}

/// Named alone, parameters near the truth, fit near the noise ceiling on every record, and
/// the augmented model file round-trips with the identified values.
inline void expect_named(const Run& r, hd::Effect e,
                         const std::vector<std::pair<hd::EffectParamId, double>>& truth) {
  ASSERT_EQ(r.d.verdict, "named") << r.d.suggestion;
  ASSERT_EQ(r.d.effects.size(), 1u);
  EXPECT_EQ(r.d.effects[0], hd::effect_name(e));
  for (auto [id, v] : truth) {
    const double est = r.d.effect_params[id], sig = r.d.effect_sigma[id];
    std::printf("parameter %d: truth %.6g estimate %.6g +- %.3g\n", static_cast<int>(id), v, est,
                sig);
    EXPECT_NEAR(est, v, std::max(4 * sig, 0.1 * std::abs(v)));
  }
  for (const auto& R : r.d.experiments) {
    std::printf("%s%s: fit q %.2f -> %.2f (ceiling %.2f), i %.2f -> %.2f (ceiling %.2f)\n",
                R.source.c_str(), R.holdout ? " [held out]" : "", R.nominal.fit_q,
                R.augmented.fit_q, R.nominal.ceiling_q, R.nominal.fit_i, R.augmented.fit_i,
                R.nominal.ceiling_i);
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

inline hd::EffectParams with(hd::Effect e, std::vector<std::pair<hd::EffectParamId, double>> v) {
  hd::EffectParams p;
  p.enable(e);
  for (auto [id, x] : v) p[id] = x;
  return p;
}

}  // namespace hidden_effect
