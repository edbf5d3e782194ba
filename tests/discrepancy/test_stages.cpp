// Unit tests of the workflow's stages (stages.hpp), each on its own value types: load, locate,
// screen, fit, rank and decide, augment, conclude.
#include <gtest/gtest.h>

#include <cmath>

#include "hasel/discrepancy/stages.hpp"
#include "hasel/identify/synthetic.hpp"

namespace hd = hasel::discrepancy;
namespace hs = hasel::discrepancy::stages;
namespace hi = hasel::identify;
using hd::Effect;
using hd::EffectParamId;

namespace {

hi::PreparedExperiment record(const hd::EffectParams& eff, int profile, double seconds,
                              unsigned seed) {
  const auto a = hd::synthetic_record(hi::synthetic_truth(), eff, 0.2, profile, seconds, 200, 5000,
                                      1e-6, 2e-6, seed);
  hi::PrepareOptions po;
  po.target_rate_Hz = 0;
  return hi::prepare_experiment(a, po);
}

hasel::model::ModelFile nominal_file() {
  hasel::model::ModelFile mf;
  mf.params = hi::synthetic_truth();
  return mf;
}

hd::DiagnoseOptions quiet_options() {
  hd::DiagnoseOptions o;
  o.num_threads = 1;
  return o;
}

hd::EffectParams mass_error(double s) {
  hd::EffectParams e;
  e.enable(Effect::kLoadMassError);
  e[EffectParamId::kMassScale] = s;
  return e;
}

const hs::Progress kQuiet{nullptr};

/// A candidate's evidence with the given score and chi-square (fit + held out = chi2).
hd::CandidateResult result(const std::string& effect, double score, double chi2, double explained,
                           double delta) {
  hd::CandidateResult c;
  c.effect = effect;
  c.score = score;
  c.chi2_fit = chi2;
  c.explained = explained;
  c.delta_score = delta;
  c.finalist = true;
  return c;
}

/// A baseline of n samples with the given chi-square, without records (for the decisions).
hs::Baseline sizes_only(double chi2, double n) {
  hs::Baseline B;
  B.chi2_total = chi2;
  B.n_total = n;
  B.excess_floor = std::sqrt(2 * n);
  B.score = chi2;
  B.fit.fit.nq = static_cast<std::size_t>(n);
  B.fit.fit.q = chi2;
  return B;
}

}  // namespace

TEST(StageLoad, RecordsAtTheirFitRateAndTheBaselineSizes) {
  const auto o = quiet_options();
  const auto B = hs::load(nominal_file(), {record({}, 0, 6, 1)}, {record({}, 1, 4, 2)}, o, kQuiet);
  ASSERT_EQ(B.P.fit.size(), 1u);
  ASSERT_EQ(B.P.hold.size(), 1u);
  EXPECT_EQ(B.candidates.size(), hd::catalogue().size());  // no list: the whole catalogue
  EXPECT_TRUE(B.nominal_fp.empty());
  EXPECT_DOUBLE_EQ(B.n_total, static_cast<double>(B.fit.fit.n() + B.fit.hold.n()));
  EXPECT_DOUBLE_EQ(B.excess_floor, std::sqrt(2 * B.n_total));
  EXPECT_DOUBLE_EQ(B.chi2_total, B.fit.fit.total() + B.fit.hold.total());
  // Effect-free: the baseline chi-square is the noise's.
  EXPECT_NEAR(B.chi2_total / B.n_total, 1.0, 0.2);
  EXPECT_THROW(hs::load(nominal_file(), {}, {}, o, kQuiet), std::invalid_argument);
}

TEST(StageLoad, RefitParametersAreFreeFromTheNominalValue) {
  auto o = quiet_options();
  o.refit_nominal = {hi::Param::kVTheta0};
  const auto B = hs::load(nominal_file(), {record({}, 0, 4, 1)}, {}, o, kQuiet);
  ASSERT_EQ(B.nominal_fp.size(), 1u);
  EXPECT_TRUE(B.nominal_fp[0].nominal);
  EXPECT_NEAR(B.fit.z[0] * B.nominal_fp[0].scale,
              hi::param_ref(hi::synthetic_truth(), hi::Param::kVTheta0),
              0.02 * std::abs(hi::param_ref(hi::synthetic_truth(), hi::Param::kVTheta0)));
}

TEST(StageLocate, NoiseFailuresNameEachFailedTest) {
  const auto o = quiet_options();
  hd::ChannelFit f;
  f.n_q = 1000;
  f.chi2_q = 1000;
  hd::ResidualTests T;
  EXPECT_TRUE(hs::noise_failures(f, T, o).empty());
  f.chi2_q = 3000;
  T.ljung_box_z = 10;
  T.ljung_box_rho_rms = 0.2;
  T.corr_V_z = 10;
  T.corr_V_max = 0.5;
  T.hold_drift_z = 10;
  T.hold_drift_sigma = 2;
  const auto fails = hs::noise_failures(f, T, o);
  EXPECT_EQ(fails, (std::vector<std::string>{"chi2", "ljung_box", "corr_V", "hold_drift"}));
  // Statistically but not practically significant: not a failure.
  T = {};
  T.corr_dVdt_z = 10;
  T.corr_dVdt_max = 0.05;
  f.chi2_q = 1000;
  EXPECT_TRUE(hs::noise_failures(f, T, o).empty());
}

TEST(StageLocate, EffectFreeIsConsistentAMassErrorIsNot) {
  const auto o = quiet_options();
  const auto clean = hs::load(nominal_file(), {record({}, 0, 6, 1)}, {}, o, kQuiet);
  const auto Lc = hs::locate(clean, o, kQuiet);
  ASSERT_EQ(Lc.experiments.size(), 1u);
  EXPECT_TRUE(Lc.consistent);
  EXPECT_FALSE(Lc.experiments[0].regimes.empty());
  const auto bad = hs::load(nominal_file(), {record(mass_error(1.2), 0, 6, 1)}, {}, o, kQuiet);
  const auto Lb = hs::locate(bad, o, kQuiet);
  EXPECT_FALSE(Lb.consistent);
  const auto& f = Lb.experiments[0].noise_failures;
  EXPECT_NE(std::find(f.begin(), f.end(), "chi2"), f.end());
}

TEST(StageScreen, JobsSkipEffectsInTheModelAndSpanTheStartGrid) {
  auto o = quiet_options();
  const auto B = hs::load(nominal_file(), {record(mass_error(1.2), 0, 4, 1)}, {}, o, kQuiet);
  auto S = hs::initial_state(B);
  S.e.enable(Effect::kSensorDelay);
  const auto jobs = hs::candidate_jobs(
      B.P, S, {Effect::kSensorDelay, Effect::kLoadMassError, Effect::kChargeRetention});
  ASSERT_EQ(jobs.size(), 2u);
  EXPECT_EQ(jobs[0].effect, Effect::kLoadMassError);
  EXPECT_EQ(jobs[0].starts.size(), hd::effect_info(Effect::kLoadMassError).params[0].starts.size());
  const auto& ret = hd::effect_info(Effect::kChargeRetention).params;
  EXPECT_EQ(jobs[1].starts.size(), ret[0].starts.size() * ret[1].starts.size());
  EXPECT_EQ(jobs[1].Q.fp.size(), 2u);
  EXPECT_TRUE(jobs[1].Q.base_e.on(Effect::kChargeRetention));
  o.finalists = 1;  // at least two finalists whatever the option
  const auto R = hs::screen(1, jobs, B.lnn, o, nullptr);
  ASSERT_EQ(R.finalists.size(), 2u);
  EXPECT_TRUE(R.jobs[0].finalist && R.jobs[1].finalist);
  // The hidden mass error has the better first-pass score.
  EXPECT_EQ(R.jobs[R.finalists[0]].effect, Effect::kLoadMassError);
}

TEST(StageFit, FinalistsConvergeToTheHiddenValue) {
  auto o = quiet_options();
  o.screen_iterations = 1;
  const auto B = hs::load(nominal_file(), {record(mass_error(1.2), 0, 4, 1)}, {}, o, kQuiet);
  const auto S = hs::initial_state(B);
  auto R = hs::screen(1, hs::candidate_jobs(B.P, S, {Effect::kLoadMassError, Effect::kSensorDelay}),
                      B.lnn, o, nullptr);
  const double first = R.jobs[0].fo.fit.total();
  hs::fit_finalists(R, o, nullptr);
  EXPECT_LE(R.jobs[0].fo.fit.total(), first);
  EXPECT_NEAR(R.jobs[0].fo.z[0] * R.jobs[0].Q.fp[0].scale, 1.2, 0.002);
  const auto c = hs::evidence(R.jobs[0], 1, S, B);
  EXPECT_EQ(c.effect, "load_mass_error");
  EXPECT_GT(c.delta_score, 100);
  EXPECT_GT(c.explained, 0.95);
  EXPECT_NEAR(c.fitted[EffectParamId::kMassScale], 1.2, 0.002);
}

TEST(StageDecide, NamesAClearDecisiveExplainingCandidate) {
  const auto B = sizes_only(20000, 10000);
  const auto S = hs::initial_state(B);
  const auto o = quiet_options();
  const auto d = hs::rank_and_decide(
      {result("b", 10500, 10500, 0.5, 9500), result("a", 10050, 10040, 0.99, 9950)}, S, B, 2, o);
  EXPECT_EQ(d.action, hs::Decision::kName);
  EXPECT_EQ(d.results[0].effect, "a");  // ranked by score
  EXPECT_TRUE(d.decisive && d.margin_ok);
}

TEST(StageDecide, AmbiguousWithoutMarginStopWithoutDecisiveEvidence) {
  const auto B = sizes_only(20000, 10000);
  const auto S = hs::initial_state(B);
  const auto o = quiet_options();
  auto d = hs::rank_and_decide(
      {result("a", 10050, 10040, 0.99, 9950), result("b", 10055, 10045, 0.99, 9945)}, S, B, 1, o);
  EXPECT_EQ(d.action, hs::Decision::kAmbiguous);
  EXPECT_EQ(d.stop_reason, "no clear margin");
  d = hs::rank_and_decide({result("a", 19995, 19990, 0.001, 5)}, S, B, 1, o);
  EXPECT_EQ(d.action, hs::Decision::kStop);
  EXPECT_EQ(d.stop_reason, "no candidate gives decisive evidence");
  // Decisive and clear but explaining 50 % in the last round: stop.
  d = hs::rank_and_decide({result("a", 15000, 15000, 0.5, 5000)}, S, B, 2, o);
  EXPECT_EQ(d.action, hs::Decision::kStop);
  EXPECT_EQ(d.stop_reason, "best candidate explains too little");
}

TEST(StageAugment, AddedEffectStaysFreeWithItsStandardErrors) {
  const auto B = sizes_only(20000, 10000);
  const auto S = hs::initial_state(B);
  hd::CandidateResult c = result("charge_retention", 10000, 10000, 1, 10000);
  c.fitted.enable(Effect::kChargeRetention);
  c.fitted[EffectParamId::kRetKappa] = 0.3;
  c.fitted[EffectParamId::kRetTau] = 1.5;
  c.nominal_params = hi::synthetic_truth();
  const auto fp = hs::effect_free_params(Effect::kChargeRetention);
  c.params = {{fp[0].name, 0.3, 0.01, 0}, {fp[1].name, 1.5, 0.02, 0}};
  const auto N = hs::add_effect(S, c);
  ASSERT_EQ(N.named.size(), 1u);
  EXPECT_EQ(N.fp.size(), 2u);
  EXPECT_NEAR(N.z[0] * N.fp[0].scale, 0.3, 1e-12);
  EXPECT_NEAR(N.z[1] * N.fp[1].scale, 1.5, 1e-12);
  EXPECT_DOUBLE_EQ(N.sigma[EffectParamId::kRetKappa], 0.01);
  EXPECT_DOUBLE_EQ(N.sigma[EffectParamId::kRetTau], 0.02);
  EXPECT_DOUBLE_EQ(N.chi2, 10000);
}

TEST(StageConclude, BelowTheNoiseIsNoDiscrepancyTooLittleIsUnexplained) {
  const auto o = quiet_options();
  hd::Diagnosis D;
  auto B = sizes_only(10050, 10000);
  auto S = hs::initial_state(B);
  hs::conclude(D, S, B, "", false, o, kQuiet);
  EXPECT_EQ(D.verdict, "no_discrepancy");
  // A named effect that removes only half of a large excess: unexplained, model reset.
  B = sizes_only(30000, 10000);
  S = hs::initial_state(B);
  S.named = {Effect::kSensorDelay};
  S.e.enable(Effect::kSensorDelay);
  S.chi2 = 20000;
  S.fit.q = 20000;
  hd::Diagnosis U;
  hs::conclude(U, S, B, "best candidate explains too little", false, o, kQuiet);
  EXPECT_EQ(U.verdict, "unexplained");
  EXPECT_TRUE(U.effects.empty());
  EXPECT_FALSE(U.effect_params.on(Effect::kSensorDelay));
}
