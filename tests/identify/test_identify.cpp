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
  for (std::size_t k = 120; k < 130; ++k) {
    raw[k] = 9.97;
    q[k] = 0.0237;
  }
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
  const auto e = hi::prepare_experiment(
      hi::synthetic_experiment(hi::synthetic_truth(), 0.15, 6000, clean, rng));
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
namespace {
void nine_experiments_round_trip(bool admissible) {
  const hm::ModelParams truth = hi::synthetic_truth();
  const auto raw = hi::paper_design(truth);
  std::vector<hi::PreparedExperiment> exps;
  for (const auto& r : raw) exps.push_back(hi::prepare_experiment(r));
  hm::ModelParams start = truth;
  std::mt19937 rng(2024);
  std::uniform_real_distribution<double> u(0.5, 1.5);
  for (int k = 0; k < hi::kNumCoefficients; ++k)
    hi::param_ref(start, static_cast<hi::Param>(k)) *= u(rng);
  hi::IdentifyOptions o;
  o.fit_current = true;
  o.starts = 4;
  // The design's current is noise-limited (10 uA against a signal that is non-zero only during
  // the ramps): eps_r stays at its value instead of being taken from the current (port fit).
  o.port = hi::PortMode::kNone;
  o.fit_drift = false;  // the synthetic laser has no creeping baseline (IdentifyDrift covers it)
  o.admissible = admissible;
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
}  // namespace

TEST(IdentifySynthetic, NineExperimentsRecoverTheTruthWithinThreeSigma) {
  nine_experiments_round_trip(/*admissible=*/true);
}

TEST(IdentifySynthetic, NineExperimentsPlainCoefficients) {
  nine_experiments_round_trip(/*admissible=*/false);
}

// Real data: identify on steps.csv, validate on the sine files. No threshold: the figures go to
// common/identify/README.md.
TEST(IdentifyRealData, EthStepsThenSines) {
  const fs::path dir = fs::path(HASEL_SHARED_DIR) / "data" / "eth-peano-hasel-60g";
  if (!fs::exists(dir / "steps.csv")) GTEST_SKIP() << "no real data at " << dir;
  const auto mf =
      hm::load_model_file(std::string(HASEL_SOURCE_DIR) + "/deploy/models/eth_peano_60g.json");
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
      std::printf("  %-20s % .5e +- %.2e %s\n", pe.name.c_str(), pe.value, pe.sigma,
                  pe.note.c_str());
  const auto& f = res.fits.front();
  std::printf("  steps.csv (identification): fit force %.2f %%  q %.2f %%  i %.2f %%\n",
              f.fit_force, f.fit_q, f.fit_i);
  EXPECT_TRUE(std::isfinite(f.fit_q));
  // Admissible by construction: no negative stiffness or damping anywhere on the range.
  const auto bad = hi::admissibility_violations(res.params);
  EXPECT_TRUE(bad.empty()) << bad.front();
  for (const auto& c : res.active_constraints) std::printf("  active constraint: %s\n", c.c_str());
  if (res.port.fitted)
    std::printf("  port: g eps_r %.4g +- %.2g, C_par %.4g nF, G_leak %.3g nS\n", res.port.g_eps_r,
                res.port.g_eps_r_sigma, res.port.C_par_F * 1e9, res.port.G_leak_S * 1e9);
  for (const char* name : {"sine_1Hz.csv", "sine_3Hz.csv", "sine_5Hz.csv", "sine_7Hz.csv"}) {
    if (!fs::exists(dir / name)) continue;
    const auto e = hi::load_experiment((dir / name).string(), po);
    hi::DriftEstimate d;  // a held-out file's baseline: its own rest samples, not fitted
    d.offset_m = e.baseline_offset_m;
    d.rate_m_per_s = e.baseline_rate_m_per_s;
    const auto v = hi::evaluate_fit(res.params, e, {}, hi::ChargeSource::kVoltage, &d, &res.port);
    std::printf(
        "  %s (validation): fit force %.2f %%  q %.2f %%  i %.2f %%  (%zu laser samples masked)\n",
        name, v.fit_force, v.fit_q, v.fit_i, e.native_masked);
    EXPECT_TRUE(std::isfinite(v.fit_q)) << name;
  }
}

// The admissible parametrisation: any point inside the bounds of the optimiser's unknowns maps
// to a model with k_j > 0 and b_j >= 0 on the whole stroke range, and the map is invertible.
TEST(IdentifyAdmissible, EveryPointInsideTheBoundsIsPassive) {
  const hm::ModelParams p = hi::synthetic_truth();
  const hi::FreeSet fs(hi::default_specs(p), p);
  ASSERT_EQ(fs.size(), hi::kNumCoefficients);
  const auto z0 = fs.to_z(p);
  const hm::ModelParams back = fs.from_z(p, z0.data());
  for (int k = 0; k < hi::kNumCoefficients; ++k) {
    const auto id = static_cast<hi::Param>(k);
    EXPECT_NEAR(hi::param_ref(back, id), hi::param_ref(p, id),
                1e-9 * std::abs(hi::param_ref(p, id)) + 1e-15)
        << hi::param_name(id);
  }
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(0.0, 1.0);
  int at_bound = 0;
  for (int trial = 0; trial < 2000; ++trial) {
    std::vector<double> z(static_cast<std::size_t>(fs.size()));
    for (int k = 0; k < fs.size(); ++k) {
      const double lo =
          std::isfinite(fs.lower_z(k)) ? fs.lower_z(k) : z0[k] - 3 * std::abs(z0[k]) - 3;
      const double hi_ =
          std::isfinite(fs.upper_z(k)) ? fs.upper_z(k) : z0[k] + 3 * std::abs(z0[k]) + 3;
      // A quarter of the draws put the unknown exactly on a bound (the worst case).
      const double r = u(rng);
      z[static_cast<std::size_t>(k)] = r < 0.25 ? lo : lo + (hi_ - lo) * u(rng);
      at_bound += r < 0.25;
    }
    const auto q = fs.from_z(p, z.data());
    const auto bad = hi::admissibility_violations(q);
    ASSERT_TRUE(bad.empty()) << bad.front();
  }
  EXPECT_GT(at_bound, 1000);
  // The plain parametrisation does let such points through (what the constraint prevents).
  hm::ModelParams neg = p;
  neg.v.lambda1_Ns_per_m2 = -10 * std::abs(neg.v.lambda0_Ns_per_m) / hi::admissible_range(p).lv_max;
  EXPECT_FALSE(hi::admissibility_violations(neg).empty());
}

TEST(IdentifyAdmissible, UserBoundOnAReparametrisedPairIsRejected) {
  const hm::ModelParams p = hi::synthetic_truth();
  auto specs = hi::default_specs(p);
  specs[static_cast<std::size_t>(hi::Param::kVTheta1)].user_bound = true;
  EXPECT_THROW(hi::FreeSet(specs, p), std::invalid_argument);
  EXPECT_NO_THROW(hi::FreeSet(specs, p, /*admissible=*/false));
}

namespace {
/// A synthetic record with a parallel capacitance, a leakage and a monitor offset added to the
/// current, and a creeping laser baseline added to q.
hasel::io::Experiment port_and_drift_experiment(double C_par, double G, double i0, double d0,
                                                double d1) {
  hi::SyntheticOptions so;
  so.ramp_s = 0.05;
  std::mt19937 rng(9);
  auto e = hi::synthetic_experiment(hi::synthetic_truth(), 0.2, 5000, so, rng);
  const auto& t = e.column("t_s");
  const auto& v = e.column("v_V");
  auto& i = e.column("i_A");
  auto& q = e.column("q_m");
  for (std::size_t k = 0; k < t.size(); ++k) {
    const std::size_t a = k > 0 ? k - 1 : 0, b = std::min(t.size() - 1, k + 1);
    const double vd = (v[b] - v[a]) / (t[b] - t[a]);
    i[k] += C_par * vd + G * v[k] + i0;
    q[k] += d0 + d1 * t[k];
  }
  return e;
}
}  // namespace

// i_meas = g d(C V)/dt + C_par dV/dt + G V + i0: the linear port fit recovers eps_r (g = 1),
// the parallel capacitance and the leakage from the current channel with the measured stroke.
TEST(IdentifyPort, CurrentGivesCapacitanceScaleParallelCapacitanceAndLeakage) {
  const double C_par = 2e-9, G = 5e-9;
  const auto p = hi::prepare_experiment(port_and_drift_experiment(C_par, G, 30e-6, 0, 0));
  const auto truth = hi::synthetic_truth();
  hm::ModelParams start = truth;
  start.eps_r *= 1.3;  // the port fit returns g eps_r, whatever eps_r the model starts from
  const auto pe = hi::fit_port({p}, start);
  ASSERT_TRUE(pe.fitted);
  std::printf(
      "g eps_r %.4f +- %.4f (truth %.4f), C_par %.4g +- %.2g F, G %.3g +- %.2g S, fit i %.2f %%\n",
      pe.g_eps_r, pe.g_eps_r_sigma, truth.eps_r, pe.C_par_F, pe.C_par_sigma, pe.G_leak_S,
      pe.G_leak_sigma, pe.fit_i.front());
  EXPECT_NEAR(pe.g_eps_r, truth.eps_r, 3 * pe.g_eps_r_sigma);
  EXPECT_LT(pe.g_eps_r_sigma, 0.05 * truth.eps_r);
  EXPECT_NEAR(pe.C_par_F, C_par, 0.05 * C_par);
  EXPECT_NEAR(pe.G_leak_S, G, 0.3 * G);
  EXPECT_GT(pe.fit_i.front(), 80.0);
}

// A creeping baseline q_meas = q + d0 + d1 t is estimated at the rest samples by prepare and
// fitted as an explicit drift term by the output error; both are reported.
TEST(IdentifyDrift, CreepingBaselineIsAnExplicitReportedTerm) {
  const double d0 = 50e-6, d1 = 100e-6;  // 0.05 mm + 0.1 mm/s
  const auto p = hi::prepare_experiment(port_and_drift_experiment(0, 0, 0, d0, d1));
  // The rest samples span only the first 0.1 s of the 2 s record: prepare estimates the
  // offset alone (a rate from them would be noise extrapolated over the record).
  EXPECT_NEAR(p.baseline_offset_m, d0, 10e-6);
  EXPECT_EQ(p.baseline_rate_m_per_s, 0.0);
  hi::IdentifyOptions o;
  o.force_stage = false;
  o.starts = 1;
  o.port = hi::PortMode::kNone;
  o.max_iterations = 30;
  auto specs = hi::default_specs(hi::synthetic_truth());
  for (auto& s : specs) s.free = false;
  specs[static_cast<std::size_t>(hi::Param::kVTheta0)].free = true;
  o.specs = specs;
  const auto res = hi::identify({p}, hi::synthetic_truth(), o);
  ASSERT_EQ(res.drifts.size(), 1u);
  const auto& d = res.drifts.front();
  EXPECT_TRUE(d.fitted);
  std::printf(
      "drift: d0 %.3g +- %.2g um (truth %.3g), d1 %.3g +- %.2g um/s (truth %.3g), fit q %.2f %%\n",
      d.offset_m * 1e6, d.offset_sigma * 1e6, (d0 + d1 * p.t[0]) * 1e6, d.rate_m_per_s * 1e6,
      d.rate_sigma * 1e6, d1 * 1e6, res.fits.front().fit_q);
  EXPECT_NEAR(d.offset_m, d0 + d1 * p.t[0], 3e-6);
  EXPECT_NEAR(d.rate_m_per_s, d1, 3e-6);
  EXPECT_GT(res.fits.front().fit_q, 98.0);
}

// A voltage monitor that reads an offset at zero command: measured and subtracted, reported.
TEST(IdentifyData, VoltageMonitorOffsetAtZeroCommandIsSubtracted) {
  auto e = small_experiment();
  const auto v = e.column("v_V");
  std::vector<double> cmd(v.size()), meas(v.size());
  for (std::size_t k = 0; k < v.size(); ++k) {
    cmd[k] = std::abs(v[k]) < 1e-9 ? 0.0 : v[k];
    meas[k] = v[k] + 12.0;
  }
  e.set_column("v_V", meas);
  e.set_column("v_cmd_V", cmd);
  const auto p = hi::prepare_experiment(e);
  EXPECT_TRUE(p.has_voltage_command);
  EXPECT_NEAR(p.voltage_offset_V, 12.0, 1e-9);
  EXPECT_NEAR(p.v.front(), 0.0, 1e-9);
}

// The geometry solved in double and lifted (fixed_geometry.hpp) gives the model's stroke terms
// in value and in every derivative: with respect to the coefficients, eps_r and the stroke.
TEST(IdentifyFixedGeometry, StrokeTermsEqualTheModelsInValueAndDerivative) {
  using J = ceres::Jet<double, 8>;
  const hm::ModelParams p = hi::synthetic_truth();
  hm::ModelParamsT<J> pj = p.cast<J>();
  pj.v.theta1_N_per_m2.v[0] = 1;
  pj.v.phi0_m.v[1] = 1;
  pj.h.theta0_N_per_m.v[2] = 1;
  pj.h.lambda1_Ns_per_m2.v[3] = 1;
  pj.v.lambda0_Ns_per_m.v[4] = 1;
  pj.eps_r.v[5] = 1;
  pj.h.phi0_m.v[6] = 1;
  const hm::HaselModelT<J> mdl(pj, J(0.2));
  const double qmax = hm::HaselModel(p, 0.2).full_zip_stroke();
  for (double f : {0.0, 0.01, 0.3, 0.7, 0.99}) {
    J q(f * qmax);
    q.v[7] = 1;  // the stroke itself (as in the integrator's Newton step)
    const auto a = mdl.stroke_terms(q);
    const auto b = hi::stroke_terms_fixed_geometry(mdl, p, q);
    const J* xa[] = {&a.C, &a.dC_dq, &a.H_s, &a.dHs_dq, &a.b, &a.pouch.l_v, &a.pouch.dlh_dq};
    const J* xb[] = {&b.C, &b.dC_dq, &b.H_s, &b.dHs_dq, &b.b, &b.pouch.l_v, &b.pouch.dlh_dq};
    for (int k = 0; k < 7; ++k) {
      EXPECT_NEAR(xb[k]->a, xa[k]->a, 1e-12 * std::abs(xa[k]->a) + 1e-30)
          << "field " << k << " f " << f;
      for (int c = 0; c < 8; ++c)
        EXPECT_NEAR(xb[k]->v[c], xa[k]->v[c],
                    1e-9 * std::abs(xa[k]->v[c]) + 1e-12 * std::abs(xa[k]->a) + 1e-30)
            << "field " << k << " lane " << c << " f " << f;
    }
  }
}

// The output-error simulation with the lifted geometry: same trajectory and same parameter
// derivatives as with the geometry in the Jet type.
TEST(IdentifyFixedGeometry, SimulationAndItsGradientAreUnchanged) {
  using J = ceres::Jet<double, 4>;
  const auto e = hi::prepare_experiment(small_experiment(8, 0.2, 5000));
  const hm::ModelParams p = hi::synthetic_truth();
  hm::ModelParamsT<J> pj = p.cast<J>();
  pj.v.theta0_N_per_m.v[0] = 1;
  pj.h.phi0_m.v[1] = 1;
  pj.v.lambda1_Ns_per_m2.v[2] = 1;
  pj.eps_r.v[3] = 1;
  hi::QuasiStaticOptions direct, lifted;
  lifted.fixed_geometry = true;
  const auto a = hi::simulate_quasi_static(pj, e.mass_kg, e.t, e.v, direct);
  const auto b = hi::simulate_quasi_static(pj, e.mass_kg, e.t, e.v, lifted);
  ASSERT_EQ(a.q.size(), b.q.size());
  double qmax = 0, dmax[4] = {0, 0, 0, 0};
  for (std::size_t k = 0; k < a.q.size(); ++k) {
    qmax = std::max(qmax, std::abs(a.q[k].a));
    for (int c = 0; c < 4; ++c) dmax[c] = std::max(dmax[c], std::abs(a.q[k].v[c]));
  }
  for (std::size_t k = 0; k < a.q.size(); ++k) {
    EXPECT_NEAR(b.q[k].a, a.q[k].a, 1e-10 * qmax) << k;
    for (int c = 0; c < 4; ++c)
      EXPECT_NEAR(b.q[k].v[c], a.q[k].v[c], 1e-8 * dmax[c]) << k << " lane " << c;
    EXPECT_NEAR(b.i[k].a, a.i[k].a, 1e-9 * std::abs(a.i[k].a) + 1e-15) << k;
  }
}
