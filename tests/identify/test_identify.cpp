// Tests of hasel_identify: data preparation, exact gradients, synthetic identification (the
// paper's 9-experiment design) and the real ETH data set (skipped when absent).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>

#include "hasel/identify/identify.hpp"
#include "hasel/identify/synthetic.hpp"
#include "hasel/model/model_file.hpp"
#include "hasel/sim/simulator.hpp"

namespace hi = hasel::identify;
namespace hm = hasel::model;
namespace fs = std::filesystem;

namespace {

hasel::io::Experiment small_experiment(unsigned seed = 3, double m = 0.2, double V = 5000) {
  std::mt19937 rng(seed);
  return hi::synthetic_experiment(hi::synthetic_truth(), m, V, {}, rng);
}

std::string expect_data_error(const hasel::io::Experiment& e) {
  try {
    hi::prepare_experiment(e);
  } catch (const hi::DataError& ex) {
    return ex.what();
  }
  ADD_FAILURE() << "no DataError";
  return {};
}

}  // namespace

TEST(IdentifyParams, NamesParseFullAndShort) {
  for (hi::Param p : hi::all_params()) EXPECT_EQ(hi::parse_param(hi::param_name(p)), p);
  EXPECT_EQ(hi::parse_param("v.phi1"), hi::Param::kVPhi1);
  EXPECT_EQ(hi::parse_param("h.lambda0"), hi::Param::kHLambda0);
  EXPECT_EQ(hi::parse_param("A"), hi::Param::kAreaM2);
  EXPECT_THROW(hi::parse_param("v.kappa"), std::invalid_argument);
}

TEST(IdentifyData, SavitzkyGolayIsExactOnPolynomials) {
  const auto c1 = hi::savgol_coefficients(5, 4, 1), c2 = hi::savgol_coefficients(5, 4, 2);
  double d1 = 0, d2 = 0;
  for (int j = -5; j <= 5; ++j) {
    const double x = 0.3 + j, y = 1 + 2 * x - 3 * x * x + 0.5 * x * x * x * x;
    d1 += c1[static_cast<std::size_t>(j + 5)] * y;
    d2 += c2[static_cast<std::size_t>(j + 5)] * y;
  }
  EXPECT_NEAR(d1, 2 - 6 * 0.3 + 2 * std::pow(0.3, 3), 1e-9);
  EXPECT_NEAR(d2, -6 + 6 * 0.09, 1e-9);
}

TEST(IdentifyData, BadDataIsRejectedWithFileAndReason) {
  auto e = small_experiment();
  e.source = "bad.csv";
  {
    auto x = e;
    x.column("q_m")[17] = std::nan("");
    const auto m = expect_data_error(x);
    EXPECT_NE(m.find("bad.csv"), std::string::npos) << m;
    EXPECT_NE(m.find("q_m"), std::string::npos) << m;
    EXPECT_NE(m.find("non-finite"), std::string::npos) << m;
  }
  {
    auto x = e;
    for (auto& c : x.values) c.resize(20);
    EXPECT_NE(expect_data_error(x).find("too few samples"), std::string::npos);
  }
  {
    auto x = e;
    auto& t = x.column("t_s");
    for (std::size_t k = 500; k < t.size(); ++k) t[k] += 0.001;  // a sampling hiccup
    const auto m = expect_data_error(x);
    EXPECT_NE(m.find("unequal sampling"), std::string::npos) << m;
  }
  {
    auto x = e;
    for (auto& v : x.column("v_V")) v = 3.0;
    EXPECT_NE(expect_data_error(x).find("no excitation"), std::string::npos);
  }
  {
    auto x = e;
    x.meta = nlohmann::json::object();
    EXPECT_NE(expect_data_error(x).find("load mass"), std::string::npos);
  }
}

TEST(IdentifyData, LaserDropoutsAreMaskedNotFitted) {
  auto e = small_experiment();
  auto& q = e.column("q_m");
  std::vector<double> raw(q.size());
  for (std::size_t k = 0; k < q.size(); ++k) raw[k] = 4.0 + q[k] / 4e-3;  // volts, as the rig
  // A burst pinned at the upper rail and an isolated spike.
  for (std::size_t k = 120; k < 130; ++k) { raw[k] = 9.97; q[k] = 0.0237; }
  q[700] += 3e-3;
  e.set_column("laser_raw_V", raw);
  const auto p = hi::prepare_experiment(e);
  EXPECT_GE(p.native_masked, 11u);
  for (std::size_t k = 120; k < 130; ++k) EXPECT_FALSE(p.q_valid[k]) << k;
  EXPECT_FALSE(p.q_valid[700]);
  const auto f = hi::evaluate_fit(hi::synthetic_truth(), p);
  EXPECT_GT(f.fit_q, 99.0);  // the masked samples do not count against the truth
}

TEST(IdentifyQuasiStatic, MatchesTheFullCvodeModel) {
  hi::SyntheticOptions clean;
  clean.q_noise_m = clean.i_noise_A = 0;
  std::mt19937 rng(1);
  const auto e = hi::prepare_experiment(hi::synthetic_experiment(hi::synthetic_truth(), 0.15, 6000, clean, rng));
  const auto tr = hi::simulate_quasi_static(hi::synthetic_truth(), e.mass_kg, e.t, e.v);
  double worst = 0;
  for (std::size_t k = 0; k < e.size(); ++k) worst = std::max(worst, std::abs(tr.q[k] - e.q[k]));
  EXPECT_LT(worst, 0.2e-6);  // well below the 1 um laser noise
  EXPECT_GT(hi::fit_percent(e.i, tr.i), 99.5);
}

TEST(IdentifyGradient, ExactMatchesCentralDifferences) {
  std::vector<hi::PreparedExperiment> exps{hi::prepare_experiment(small_experiment(5, 0.15, 4000)),
                                           hi::prepare_experiment(small_experiment(6, 0.25, 6000))};
  hm::ModelParams p = hi::synthetic_truth();
  std::vector<hi::Param> ids;
  for (int k = 0; k < hi::kNumCoefficients; ++k) ids.push_back(static_cast<hi::Param>(k));
  ids.push_back(hi::Param::kEpsR);
  ids.push_back(hi::Param::kAreaM2);
  for (auto id : ids) hi::param_ref(p, id) *= 1.03;
  const auto ge = hi::output_error_gradient(exps, p, ids, true);
  const auto gf = hi::output_error_gradient(exps, p, ids, false, 1e-6);
  double gmax = 0;
  for (double g : ge) gmax = std::max(gmax, std::abs(g));
  for (std::size_t k = 0; k < ids.size(); ++k)
    EXPECT_NEAR(ge[k], gf[k], 1e-5 * std::abs(ge[k]) + 1e-9 * gmax) << hi::param_name(ids[k]);
}

// The paper's design: m = 150, 200, 250 g x V = 4, 5, 6 kV; laser noise 1 um, current noise
// 10 uA (0.5 % of a 2 mA monitor). Start: every coefficient perturbed by up to +-50 %.
TEST(IdentifySynthetic, NineExperimentsRecoverTheTruthWithinThreeSigma) {
  const hm::ModelParams truth = hi::synthetic_truth();
  const auto raw = hi::paper_design(truth);
  std::vector<hi::PreparedExperiment> exps;
  for (const auto& r : raw) exps.push_back(hi::prepare_experiment(r));
  hm::ModelParams start = truth;
  std::mt19937 rng(2024);
  std::uniform_real_distribution<double> u(0.5, 1.5);
  for (int k = 0; k < hi::kNumCoefficients; ++k) hi::param_ref(start, static_cast<hi::Param>(k)) *= u(rng);
  hi::IdentifyOptions o;
  o.fit_current = true;
  o.starts = 4;
  const auto res = hi::identify(exps, start, o);
  std::printf("identification: %.1f s, chi2_red %.3f\n", res.total_time_s, res.chi2_reduced);
  int identifiable = 0;
  for (const auto& pe : res.estimates) {
    if (!pe.free) continue;
    const double tv = hi::param_ref(truth, pe.id);
    const double z = (pe.value - tv) / pe.sigma;
    std::printf("  %-20s truth % .4e est % .4e +- %.2e (%+.2f sigma) %s\n", pe.name.c_str(), tv,
                pe.value, pe.sigma, z, pe.identifiable ? "" : "[not identifiable]");
    EXPECT_LT(std::abs(z), 3.0) << pe.name;
    identifiable += pe.identifiable;
  }
  EXPECT_GE(identifiable, 6);  // the vertical pair at least
  for (const auto& f : res.fits) {
    std::printf("  %-34s fit force %.2f %%  q %.2f %%  i %.2f %%\n", f.source.c_str(), f.fit_force,
                f.fit_q, f.fit_i);
    EXPECT_GE(f.fit_force, 98.0) << f.source;
    EXPECT_GE(f.fit_q, 98.0) << f.source;
  }
  // The result is a valid model file.
  hm::ModelFile mf;
  mf.params = res.params;
  const std::string path = (fs::temp_directory_path() / "hasel_identify_fitted.json").string();
  hm::save_model_file(mf, path);
  EXPECT_NO_THROW(hm::load_model_file(path));
  fs::remove(path);
}

// Real data: identify on steps.csv, validate on the sine files. No threshold: the figures go to
// common/identify/README.md.
TEST(IdentifyRealData, EthStepsThenSines) {
  const fs::path dir = fs::path(HASEL_SHARED_DIR) / "data" / "eth-peano-hasel-60g";
  if (!fs::exists(dir / "steps.csv")) GTEST_SKIP() << "no real data at " << dir;
  const auto mf = hm::load_model_file(std::string(HASEL_SOURCE_DIR) + "/deploy/models/eth_peano_60g.json");
  hi::PrepareOptions po;
  po.target_rate_Hz = 100;  // 2 kHz -> 100 Hz keeps the test short (README: 200 Hz figures)
  po.load_mass_kg = 0.060;
  const auto steps = hi::load_experiment((dir / "steps.csv").string(), po);
  hi::IdentifyOptions o;
  hi::ParamSpecs specs = hi::default_specs(mf.params);
  // One load mass: phi1 (the load dependence of the rest lengths, eq. 33) cannot be separated
  // from phi0, so it stays at the model file's value.
  specs[static_cast<std::size_t>(hi::Param::kVPhi1)].free = false;
  specs[static_cast<std::size_t>(hi::Param::kHPhi1)].free = false;
  o.specs = specs;
  o.starts = 2;
  o.max_iterations = 40;
  const auto res = hi::identify({steps}, mf.params, o);
  std::printf("steps.csv: identification %.1f s, %zu of %zu native laser samples masked\n",
              res.total_time_s, steps.native_masked, steps.native_samples);
  for (const auto& pe : res.estimates)
    if (pe.free)
      std::printf("  %-20s % .5e +- %.2e %s\n", pe.name.c_str(), pe.value, pe.sigma, pe.note.c_str());
  const auto& f = res.fits.front();
  std::printf("  steps.csv (identification): fit force %.2f %%  q %.2f %%  i %.2f %%\n", f.fit_force,
              f.fit_q, f.fit_i);
  EXPECT_TRUE(std::isfinite(f.fit_q));
  for (const char* name : {"sine_1Hz.csv", "sine_3Hz.csv", "sine_5Hz.csv", "sine_7Hz.csv"}) {
    if (!fs::exists(dir / name)) continue;
    const auto e = hi::load_experiment((dir / name).string(), po);
    const auto v = hi::evaluate_fit(res.params, e);
    std::printf("  %s (validation): fit force %.2f %%  q %.2f %%  i %.2f %%  (%zu laser samples masked)\n",
                name, v.fit_force, v.fit_q, v.fit_i, e.native_masked);
    EXPECT_TRUE(std::isfinite(v.fit_q)) << name;
  }
}
