// Practical significance, bounds and what is left once named (issue: a discrepancy workflow
// that holds on real data). The records here are made by other code than the catalogue's own
// generator where the point is a form the catalogue does not have: the CVODE simulator (full
// electrical port) with an ADC's quantisation, and a position sensor whose gain bends.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <random>

#include "hasel/discrepancy/stages.hpp"
#include "hasel/identify/synthetic.hpp"
#include "hasel/sim/simulator.hpp"
#include "hidden_effect_support.hpp"

namespace hd = hasel::discrepancy;
namespace hs = hasel::discrepancy::stages;
namespace hi = hasel::identify;
using hd::Effect;
using hd::EffectParamId;
using namespace hidden_effect;

namespace {

/// An effect-free record as the rig writes it: the CVODE simulator (not the quasi-static model
/// the diagnosis simulates), sampled at `rate`, q and i with small noise and quantised by a
/// 16-bit ADC over 10 V (laser 1 mm/V, current monitor 0.2 mA/V, as deploy/services).
hasel::io::Experiment adc_record(int profile, double seconds, double rate, unsigned seed,
                                 double mass = 0.2) {
  const auto truth = hi::synthetic_truth();
  std::vector<double> t, v;
  for (std::size_t k = 0; k <= static_cast<std::size_t>(std::lround(seconds * rate)); ++k) {
    t.push_back(k / rate);
    v.push_back(hd::synthetic_voltage(profile, t.back(), seconds, 4500, seed));
  }
  const hasel::sim::PiecewiseLinear input(t, v);
  const auto pts = hasel::sim::simulate(truth, hd::EffectParams{}, mass, input, t.back(), rate);
  std::mt19937 rng(seed);
  std::normal_distribution<double> n01(0.0, 1.0);
  const double lsb_V = 10.0 / 65536.0;
  auto adc = [&](double x, double per_V, double noise) {
    return std::round((x + noise * n01(rng)) / per_V / lsb_V) * lsb_V * per_V;
  };
  hasel::io::Experiment e;
  e.columns = {"t_s", "v_V", "q_m", "i_A"};
  e.values.assign(4, {});
  for (std::size_t k = 0; k < pts.size() && k < t.size(); ++k) {
    e.values[0].push_back(t[k]);
    e.values[1].push_back(v[k]);
    e.values[2].push_back(adc(pts[k].q_meas_m, 1e-3, 0.2e-6));
    e.values[3].push_back(adc(pts[k].i_A, 2e-4, 50e-9));
  }
  e.meta = {{"load_mass_kg", mass}, {"description", "effect-free CVODE record, 16-bit ADC"}};
  e.source = "adc-" + std::to_string(profile) + "-" + std::to_string(seed);
  return e;
}

hd::Diagnosis diagnose_records(const hasel::io::Experiment& a, const hasel::io::Experiment& b,
                               const hd::DiagnoseOptions& extra = {}) {
  hi::PrepareOptions po;
  po.target_rate_Hz = 0;
  hasel::model::ModelFile mf;
  mf.params = hi::synthetic_truth();
  hd::DiagnoseOptions o = extra;
  o.num_threads = 1;
  o.progress = [](const std::string& s) { std::printf("%s\n", s.c_str()); };
  return hd::diagnose(mf, {hi::prepare_experiment(a, po)}, {hi::prepare_experiment(b, po)}, o);
}

void print(const hd::Diagnosis& d) {
  std::printf("verdict %s", d.verdict.c_str());
  for (const auto& e : d.effects) std::printf(" %s", e.c_str());
  std::printf("\n%s\n", d.suggestion.c_str());
  for (const auto& n : d.notes) std::printf("note: %s\n", n.c_str());
}

}  // namespace

TEST(SignificanceUnits, ExplainedFractionIsInZeroOneAndPerChannel) {
  // A current channel fitted below its noise (chi2 << n, an over-estimated sigma) does not
  // hide the stroke's excess, and no candidate explains more than all of it.
  hs::Chi2 before{1300, 200, 1000, 1000}, after{1000, 200, 1000, 1000},
      worse{2000, 900, 1000, 1000};
  const double e0 = hs::excess_of(before, {}), e1 = hs::excess_of(after, {});
  EXPECT_DOUBLE_EQ(e0, 300);
  EXPECT_DOUBLE_EQ(e1, 0);
  EXPECT_DOUBLE_EQ(hs::explained_fraction(e0, e1, std::sqrt(4000.0)), 1.0);
  EXPECT_DOUBLE_EQ(hs::explained_fraction(e0, hs::excess_of(worse, {}), 10), 0.0);
  // An excess below its noise fluctuation: a large chi-square gain is still at most 1.
  EXPECT_LE(hs::explained_fraction(5, 0, std::sqrt(2 * 1e5)), 1.0);
  for (double a : {0.0, 3.0, 50.0, 500.0})
    for (double b : {0.0, 1.0, 100.0, 1e4}) {
      const double f = hs::explained_fraction(a, b, 20);
      EXPECT_GE(f, 0.0);
      EXPECT_LE(f, 1.0);
    }
}

TEST(SignificanceUnits, RemainderMustBeNoiseOnEveryChannel) {
  hd::DiagnoseOptions o;
  std::string why;
  EXPECT_TRUE(hs::remainder_consistent({1050, 980, 1000, 1000}, {2100, 0, 2000, 0}, o, &why))
      << why;
  EXPECT_FALSE(hs::remainder_consistent({1050, 2400, 1000, 1000}, {2100, 0, 2000, 0}, o, &why));
  EXPECT_NE(why.find("fit i"), std::string::npos) << why;
}

// The rig's own effect-free recording, in the form the rig writes it (another simulator than the
// diagnosis's, ADC-quantised, long, precise sensors): no effect may be named.
TEST(SignificanceDiagnose, EffectFreeAdcRecordOfTheCvodeSimulatorNamesNothing) {
  const auto d = diagnose_records(adc_record(3, 12, 500, 41), adc_record(5, 8, 500, 42));
  print(d);
  EXPECT_NE(d.verdict, "named");
  for (const auto& c : d.candidates) {
    EXPECT_GE(c.explained, 0.0) << c.effect;
    EXPECT_LE(c.explained, 1.0) << c.effect;
  }
}

// A mass error of 0.4 %: statistically decisive on precise records, but inside the 1 %
// engineering tolerance of a load mass and changing the stroke by far less than the noise.
TEST(SignificanceDiagnose, ADecisiveButNegligibleMassErrorIsNoDiscrepancy) {
  CaseOptions c;
  c.fit_s = 12;
  c.q_noise_m = 0.3e-6;
  const auto r = run_case(with(Effect::kLoadMassError, {{EffectParamId::kMassScale, 1.004}}), c);
  print(r.d);
  EXPECT_EQ(r.d.verdict, "no_discrepancy");
  bool noted = false;
  for (const auto& cr : r.d.candidates)
    noted = noted || (cr.checked && !cr.practical && cr.effect == "load_mass_error");
  EXPECT_TRUE(noted) << "the candidate is noted with why it does not matter";
}

// A sensor delay beyond the catalogue's upper bound (50 ms): the fit pins it there; it must not
// be named, and the report says which bound.
TEST(SignificanceDiagnose, AnEstimateAtItsBoundIsNotNamedAndTheBoundIsReported) {
  CaseOptions c;
  c.candidates = {Effect::kSensorDelay, Effect::kLoadMassError};
  const auto r = run_case(with(Effect::kSensorDelay, {{EffectParamId::kDelay, 0.08}}), c);
  print(r.d);
  EXPECT_NE(r.d.verdict, "named");
  EXPECT_NE(r.d.suggestion.find("upper bound"), std::string::npos) << r.d.suggestion;
}

// A position sensor whose gain bends (q_meas = q (1 + 0.15 q / 1 mm)): not in the catalogue.
// A catalogue effect may soak up part of it, but what is left is not noise: no name.
TEST(SignificanceDiagnose, OutOfCatalogueSensorNonlinearityIsNotNamed) {
  CaseOptions c;
  c.tamper = [](hasel::io::Experiment& e) {
    for (double& q : e.column("q_m")) q = q * (1.0 + 0.15 * q / 1e-3);
  };
  const auto r = run_case({}, c);
  print(r.d);
  EXPECT_NE(r.d.verdict, "named");
  EXPECT_NE(r.d.verdict, "no_discrepancy");
}

namespace {

/// The suite's large-case records: random steps and ramps off the sample grid (fit) and a
/// triangle (held out) at 400 Hz, 0.35 kg, 6 kV, 0.7 um / 2.5 uA of noise.
hs::Baseline kinked_baseline(const hd::EffectParams& eff, unsigned seed) {
  const auto truth = hi::synthetic_truth();
  hi::PrepareOptions po;
  po.target_rate_Hz = 0;
  const auto a = hd::synthetic_record(truth, eff, 0.35, 6, 8, 400, 6000, 0.7e-6, 2.5e-6, seed);
  const auto b = hd::synthetic_record(truth, eff, 0.35, 4, 5, 400, 6000, 0.7e-6, 2.5e-6, seed + 1);
  hasel::model::ModelFile mf;
  mf.params = truth;
  hd::DiagnoseOptions o;
  o.num_threads = 1;
  return hs::load(mf, {hi::prepare_experiment(a, po)}, {hi::prepare_experiment(b, po)}, o,
                  hs::Progress{nullptr});
}

void print_chi2(const char* what, const hs::Chi2& c) {
  std::printf("%s: q %.4g (n %zu) i %.4g (n %zu)\n", what, c.nq ? c.q / c.nq : 0.0, c.nq,
              c.ni ? c.i / c.ni : 0.0, c.ni);
}

}  // namespace

// The exact model on records whose voltage kinks between the samples: what is left is the
// input's sampling (the model interpolates V linearly), not a further effect. The remainder
// rule measures against the noise plus that floor; a 5 % mass error on top is still a remainder.
TEST(SignificanceUnits, RemainderIsMeasuredAgainstTheInputSamplingFloor) {
  hd::DiagnoseOptions o;
  const auto B = kinked_baseline({}, 310);
  print_chi2("exact model, fit", B.fit.fit);
  print_chi2("exact model, held out", B.fit.hold);
  print_chi2("input floor, fit", B.input_floor_fit);
  print_chi2("input floor, held out", B.input_floor_hold);
  std::string why;
  const bool plain = hs::remainder_consistent(B.fit.fit, B.fit.hold, o, &why);
  std::printf("without the floor: %s %s\n", plain ? "consistent" : "not consistent", why.c_str());
  why.clear();
  EXPECT_TRUE(hs::remainder_consistent(B.fit.fit, B.fit.hold, o, &why, B.input_floor_fit,
                                       B.input_floor_hold))
      << why;

  hd::EffectParams m;
  m.enable(Effect::kLoadMassError);
  m[EffectParamId::kMassScale] = 1.05;
  const auto M = kinked_baseline(m, 312);
  print_chi2("5 % mass error, fit", M.fit.fit);
  print_chi2("5 % mass error, held out", M.fit.hold);
  why.clear();
  EXPECT_FALSE(hs::remainder_consistent(M.fit.fit, M.fit.hold, o, &why, M.input_floor_fit,
                                        M.input_floor_hold));
}
