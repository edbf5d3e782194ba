// The diagnosis workflow around the catalogue: the fit-rate choice, the residual tests behind
// the no_discrepancy rule, load-change segmentation, the ambiguous verdict and the CLI.
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>
#include <string>

#include "hasel/discrepancy/diagnose.hpp"
#include "hasel/discrepancy/fit_rate.hpp"
#include "hasel/identify/synthetic.hpp"
#include "hasel/io/experiment_csv.hpp"
#include "hasel/model/model_file.hpp"

namespace hd = hasel::discrepancy;
namespace hi = hasel::identify;
namespace fs = std::filesystem;
using hd::Effect;
using hd::EffectParamId;

namespace {

hi::PreparedExperiment prepared(const hasel::io::Experiment& e) {
  hi::PrepareOptions po;
  po.target_rate_Hz = 0;
  return hi::prepare_experiment(e, po);
}

std::vector<std::uint8_t> ones(std::size_t n) { return std::vector<std::uint8_t>(n, 1); }

}  // namespace

// A record at 1 kHz is fitted at a validated lower rate; the decimated nominal model matches
// the decimated nominal trajectory to a small fraction of the noise on the unmasked samples.
TEST(DiagnoseFitRate, ChoosesALowerValidatedRate) {
  const auto truth = hi::synthetic_truth();
  const auto e = prepared(hd::synthetic_record(truth, {}, 0.2, 3, 14.0, 1000, 5000, 1e-6, 2e-6, 3));
  std::string log;
  hd::FitRateOptions fo;
  const auto r = hd::make_fit_record(e, e.i, hi::noise_sigma(e.i), truth, {}, {}, true, fo, &log);
  std::printf("%s\n", log.c_str());
  EXPECT_GT(r.factor, 1);
  EXPECT_EQ(r.factor % 2, 1);
  EXPECT_LE(r.masked_fraction, fo.max_masked);
  EXPECT_LE(r.err_rms_q, fo.max_rms_sigma);
  EXPECT_LE(r.err_rms_i, fo.max_rms_sigma);
  EXPECT_NEAR(r.sigma_q, e.sigma_q_m / std::sqrt(r.factor), 1e-15);
  // Fixed and native rates.
  fo.rate_Hz = 200;
  EXPECT_EQ(hd::make_fit_record(e, e.i, 2e-6, truth, {}, {}, true, fo).factor, 5);
  fo.rate_Hz = -1;
  EXPECT_EQ(hd::make_fit_record(e, e.i, 2e-6, truth, {}, {}, true, fo).factor, 1);
}

// Catmull-Rom delay: exact for a quadratic (third-order accurate).
TEST(DiagnoseFitRate, DelayInterpolationIsExactForQuadratics) {
  std::vector<double> q(50);
  const double dt = 0.01;
  auto f = [](double t) { return 1 + 2 * t - 3 * t * t; };
  for (std::size_t k = 0; k < q.size(); ++k) q[k] = f(k * dt);
  const double tau = 0.0237;
  const auto d = hd::measured_stroke(q, true, tau, dt, 0.0);
  for (std::size_t k = 5; k + 2 < q.size(); ++k) EXPECT_NEAR(d[k], f(k * dt - tau), 1e-12) << k;
}

TEST(DiagnoseResidualTests, WhiteNoisePassesStructuredResidualsFail) {
  const std::size_t n = 4000;
  const double dt = 0.005, sigma = 1e-6;
  std::vector<double> t(n), v(n), noise(n);
  std::mt19937 rng(5);
  std::normal_distribution<double> N(0, sigma);
  for (std::size_t k = 0; k < n; ++k) {
    t[k] = k * dt;
    const double x = t[k];
    // Two holds and ramps between them.
    v[k] = x < 2     ? 0
           : x < 2.5 ? 8000 * (x - 2)
           : x < 9   ? 4000
           : x < 9.5 ? 4000 - 8000 * (x - 9)
                     : 0;
    noise[k] = N(rng);
  }
  const auto reg = hd::segment_regimes(t, v);
  const auto white = hd::residual_tests(t, v, noise, {}, ones(n), sigma, reg);
  EXPECT_LT(white.ljung_box_z, 4);
  EXPECT_LT(white.corr_V_z, 4.5);
  EXPECT_LT(white.corr_dVdt_z, 4.5);
  EXPECT_LT(white.hold_drift_z, 4);
  EXPECT_LT(white.loop_area_z, 4);
  // Drift in the hold.
  auto drift = noise;
  for (std::size_t k = 0; k < n; ++k)
    if (reg[k] == 3) drift[k] += 2e-6 * (t[k] - 2.5);
  EXPECT_GT(hd::residual_tests(t, v, drift, {}, ones(n), sigma, reg).hold_drift_z, 10);
  // Proportional to dV/dt (a delay-like residual).
  auto rate = noise;
  for (std::size_t k = 1; k + 1 < n; ++k) rate[k] += 3e-10 * (v[k + 1] - v[k - 1]) / (2 * dt);
  const auto tr = hd::residual_tests(t, v, rate, {}, ones(n), sigma, reg);
  EXPECT_GT(tr.corr_dVdt_z, 10);
  EXPECT_GT(std::abs(tr.corr_dVdt_max), 0.1);
  // A loop: offset by the direction of the last motion (hysteresis-like).
  auto loop = noise;
  double dir = 0;
  for (std::size_t k = 1; k < n; ++k) {
    if (v[k] != v[k - 1]) dir = v[k] > v[k - 1] ? -1 : 1;
    if (v[k] > 0) loop[k] += 3e-6 * dir;
  }
  const auto tl = hd::residual_tests(t, v, loop, {}, ones(n), sigma, reg);
  EXPECT_GT(tl.loop_area_z, 10);
  EXPECT_GT(std::abs(tl.loop_area), 0.02);
}

TEST(DiagnoseRegimes, FrequencyBandsSeparateSlowAndFastExcitation) {
  // 0-3 s held at 3 kV, 3-7 s a 1 Hz sine, 7-11 s a 5 Hz sine (both +-1.5 kV about 3 kV), then 0 V.
  std::vector<double> t, v;
  for (int k = 0; k <= 13 * 500; ++k) {
    const double x = k / 500.0;
    t.push_back(x);
    v.push_back(x < 3    ? 3000
                : x < 7  ? 3000 + 1500 * std::sin(2 * M_PI * 1.0 * (x - 3))
                : x < 11 ? 3000 + 1500 * std::sin(2 * M_PI * 5.0 * (x - 7))
                         : 0.0);
  }
  const auto b = hd::frequency_bands(t, v);
  auto at = [&](double x) { return b[static_cast<std::size_t>(std::lround(x * 500))]; };
  EXPECT_EQ(at(1.0), 0);                               // hold
  EXPECT_EQ(at(5.0), 1);                               // 1 Hz
  EXPECT_EQ(at(9.0), 2);                               // 5 Hz
  EXPECT_EQ(at(12.8), 0);                              // rest at 0 V
  EXPECT_EQ(hd::frequency_bands(t, v, 0.5)[2500], 2);  // 1 Hz is high against a 0.5 Hz split
  // The diagnosis reports both bands beside the voltage regimes.
  const auto truth = hi::synthetic_truth();
  const auto e = prepared(hd::synthetic_record(truth, {}, 0.2, 5, 8.0, 200, 5000, 1e-6, 2e-6, 7));
  hasel::model::ModelFile mf;
  mf.params = truth;
  hd::DiagnoseOptions o;
  o.num_threads = 1;
  o.candidates = {Effect::kLeakage};
  const auto d = hd::diagnose(mf, {e}, {}, o);
  bool low = false, high = false;
  for (const auto& r : d.experiments[0].regimes) {
    low = low || (r.regime == "low_frequency" && r.n > 0);
    high = high || (r.regime == "high_frequency" && r.n > 0);
  }
  EXPECT_TRUE(low);   // the chirp starts at 0.5 Hz
  EXPECT_TRUE(high);  // and ends at 5 Hz
}

TEST(DiagnoseLoadEvents, FromColumnOrSidecarAndSegmented) {
  const auto truth = hi::synthetic_truth();
  auto e = hd::synthetic_record(truth, {}, 0.2, 3, 7.0, 200, 5000, 1e-6, 2e-6, 4);
  // Sidecar form (the scenario files' "load_changes").
  e.meta["load_changes"] = {{{"t_s", 3.0}, {"load_mass_kg", 0.3}},
                            {{"t_s", 5.0}, {"load_mass_kg", 0.2}}};
  auto ev = hd::load_events(e);
  ASSERT_EQ(ev.size(), 2u);
  EXPECT_DOUBLE_EQ(ev[0].t_s, 3.0);
  EXPECT_DOUBLE_EQ(ev[0].mass_kg, 0.3);
  // Column form (hasel experiment / hasel export): takes precedence.
  std::vector<double> m(e.rows());
  const std::vector<double> t = e.column("t_s");  // a copy: set_column may reallocate
  for (std::size_t k = 0; k < m.size(); ++k) m[k] = t[k] >= 2.0 ? 0.25 : 0.2;
  e.set_column("load_mass_kg", m);
  ev = hd::load_events(e);
  ASSERT_EQ(ev.size(), 1u);
  EXPECT_NEAR(ev[0].t_s, 2.0, 1e-9);
  EXPECT_DOUBLE_EQ(ev[0].mass_kg, 0.25);
  const auto reg = hd::segment_regimes(t, e.column("v_V"), ev, 0.5);
  for (std::size_t k = 0; k < t.size(); ++k) {
    if (t[k] >= 2.0 && t[k] < 2.5) {
      EXPECT_EQ(reg[k], 5) << t[k];
    } else {
      EXPECT_NE(reg[k], 5) << t[k];
    }
  }
  // The diagnosis reports one segment per constant-load interval.
  const auto p = prepared(e);
  hasel::model::ModelFile mf;
  mf.params = truth;
  hd::DiagnoseOptions o;
  o.num_threads = 1;
  o.candidates = {Effect::kLeakage};
  o.load_events[p.source] = ev;
  const auto d = hd::diagnose(mf, {p}, {}, o);
  ASSERT_EQ(d.experiments.size(), 1u);
  ASSERT_EQ(d.experiments[0].load_segments.size(), 2u);
  EXPECT_DOUBLE_EQ(d.experiments[0].load_segments[1].mass_kg, 0.25);
  bool has_regime = false;
  for (const auto& s : d.experiments[0].regimes)
    has_regime = has_regime || s.regime == "load_change";
  EXPECT_TRUE(has_regime);
}

TEST(DiagnoseLoadEvents, AKnownLoadChangeIsSimulatedNotReportedAsADiscrepancy) {
  // 200 g, then 300 g from t = 3 s (on the sample grid), in both records: the diagnosis
  // simulates the known schedule (momentum kept), so an effect-free record stays clean. The
  // same records with the schedule withheld are not (the test's teeth).
  const auto truth = hi::synthetic_truth();
  const std::vector<hd::LoadEvent> loads{{3.0, 0.3}};
  const auto a = hd::synthetic_record(truth, {}, 0.2, 0, 10.0, 200, 5000, 1e-6, 2e-6, 41, loads);
  const auto b = hd::synthetic_record(truth, {}, 0.2, 1, 6.0, 200, 5000, 1e-6, 2e-6, 42, loads);
  const auto pa = prepared(a), pb = prepared(b);
  hasel::model::ModelFile mf;
  mf.params = truth;
  hd::DiagnoseOptions o;
  o.num_threads = 1;
  o.candidates = {Effect::kLoadMassError, Effect::kLeakage};
  o.load_events[pa.source] = hd::load_events(a);
  o.load_events[pb.source] = hd::load_events(b);
  ASSERT_EQ(o.load_events[pa.source].size(), 1u);
  const auto known = hd::diagnose(mf, {pa}, {pb}, o);
  EXPECT_EQ(known.verdict, "no_discrepancy");
  for (const auto& R : known.experiments)
    EXPECT_GT(R.nominal.fit_q, R.nominal.ceiling_q - 0.05) << R.source;
  o.load_events.clear();
  const auto withheld = hd::diagnose(mf, {pa}, {pb}, o);
  EXPECT_NE(withheld.verdict, "no_discrepancy");
  EXPECT_LT(withheld.experiments[0].nominal.fit_q, known.experiments[0].nominal.fit_q - 1.0);
}

// Zipping threshold hidden in records at one voltage level (fast ramps, 18 um noise), stroke only:
// a load-mass error shifts the one equilibrium just as well, so the two explain the data nearly
// equally and the verdict must be ambiguous, naming both and an experiment that separates them.
TEST(DiagnoseVerdict, AmbiguousWhenTheExcitationCannotSeparateTwoEffects) {
  const auto truth = hi::synthetic_truth();
  hd::EffectParams eff;
  eff.enable(Effect::kZippingThreshold);
  eff[EffectParamId::kVOn] = 400;
  const auto a =
      prepared(hd::synthetic_record(truth, eff, 0.2, 2, 8.0, 100, 5000, 18e-6, 2e-6, 21));
  const auto b =
      prepared(hd::synthetic_record(truth, eff, 0.2, 2, 6.0, 100, 5000, 18e-6, 2e-6, 22));
  hasel::model::ModelFile mf;
  mf.params = truth;
  hd::DiagnoseOptions o;
  o.num_threads = 1;
  o.use_current = false;
  o.candidates = {Effect::kZippingThreshold, Effect::kLoadMassError};
  o.progress = [](const std::string& s) { std::printf("%s\n", s.c_str()); };
  const auto d = hd::diagnose(mf, {a}, {b}, o);
  ASSERT_EQ(d.verdict, "ambiguous") << d.suggestion;
  ASSERT_EQ(d.top.size(), 2u);
  EXPECT_TRUE((d.top[0] == "zipping_threshold" && d.top[1] == "load_mass_error") ||
              (d.top[1] == "zipping_threshold" && d.top[0] == "load_mass_error"));
  EXPECT_NE(d.suggestion.find("zipping_threshold"), std::string::npos);
  EXPECT_NE(d.suggestion.find("load_mass_error"), std::string::npos);
  EXPECT_TRUE(d.effects.empty());
  const auto j = hd::report_json(d);
  EXPECT_EQ(j["verdict"], "ambiguous");
  EXPECT_EQ(j["top_candidates"].size(), 2u);
}

#ifdef HASEL_CLI
// hasel diagnose on small CSVs in a temporary directory: exit status, progress lines, every
// output file, a report.json that parses with the verdict.
TEST(DiagnoseCli, WritesEveryOutputAndPrintsProgress) {
  if (!fs::exists(HASEL_CLI)) GTEST_SKIP() << HASEL_CLI << " not built";
  const fs::path dir =
      fs::temp_directory_path() / ("hasel_diagnose_cli_" + std::to_string(::getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const auto truth = hi::synthetic_truth();
  hd::EffectParams eff;
  eff.enable(Effect::kLeakage);
  eff[EffectParamId::kLeakG] = 5e-9;
  hasel::io::write_experiment(
      hd::synthetic_record(truth, eff, 0.2, 0, 6.0, 200, 5000, 1e-6, 2e-6, 31),
      (dir / "fit.csv").string());
  hasel::io::write_experiment(
      hd::synthetic_record(truth, eff, 0.2, 1, 4.0, 200, 5000, 1e-6, 2e-6, 32),
      (dir / "hold.csv").string());
  hasel::model::ModelFile mf;
  mf.params = truth;
  mf.description = "synthetic truth";
  hasel::model::save_model_file(mf, (dir / "model.json").string());
  const std::string out = (dir / "out").string();
  const std::string cmd = std::string(HASEL_CLI) + " diagnose --model " +
                          (dir / "model.json").string() + " --data " + (dir / "fit.csv").string() +
                          " --holdout " + (dir / "hold.csv").string() + " --out " + out +
                          " --candidates leakage,sensor_delay --rounds 1 --threads 1 2>&1";
  FILE* p = ::popen(cmd.c_str(), "r");
  ASSERT_NE(p, nullptr);
  std::string text;
  std::array<char, 512> buf{};
  while (std::fgets(buf.data(), buf.size(), p)) text += buf.data();
  const int status = ::pclose(p);
  std::printf("%s\n", text.c_str());
  ASSERT_EQ(status, 0);
  EXPECT_NE(text.find("round 1"), std::string::npos);
  EXPECT_NE(text.find("s] baseline"), std::string::npos);  // progress lines carry the elapsed time
  EXPECT_NE(text.find("verdict: named leakage"), std::string::npos);
  for (const char* f : {"report.json", "report.md", "augmented_model.json"})
    EXPECT_TRUE(fs::exists(fs::path(out) / f)) << f;
  int svgs = 0;
  for (const auto& de : fs::directory_iterator(out)) svgs += de.path().extension() == ".svg";
  EXPECT_EQ(svgs, 2);
  std::ifstream js(fs::path(out) / "report.json");
  const auto j = nlohmann::json::parse(js);
  EXPECT_EQ(j["verdict"], "named");
  EXPECT_EQ(j["effects"][0], "leakage");
  EXPECT_EQ(j["experiments"].size(), 2u);
  const auto aug = hasel::model::load_model_file((fs::path(out) / "augmented_model.json").string());
  ASSERT_EQ(aug.effects.size(), 1u);
  EXPECT_EQ(aug.effects[0]["type"], "leakage");
  fs::remove_all(dir);
}
#endif
