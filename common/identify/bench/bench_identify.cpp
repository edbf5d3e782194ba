// bench_identify: wall time of the 9-experiment synthetic identification (paper design) and
// exact (Jet) gradients against central finite differences: time per gradient and agreement.
// Usage: bench_identify [--substeps N] [--starts N] [--seed S]
//        bench_identify --eth [--rate HZ] [--baseline-full 1] [--dir DATA_DIR] [--reduce 1]
//                       [--protocol-only 1] [--kind diamond|arc]
// --eth: the five measured ETH files (HASEL_SHARED_DIR/data/eth-peano-hasel-60g) at --rate
// (default 200 Hz). Prints the time of one force-fit and one output-error cost + Jacobian
// evaluation with the previous configuration (geometry in the Jet type at every residual,
// cubic line search: IdentifyOptions::reuse_geometry and cost_only_line_search off) and with
// the current one, their ratios, then the protocol (fitted on steps.csv, the sines
// held out) and the wall time of the identification of all five files together with the
// current defaults; --baseline-full 1 also runs that with the previous configuration and
// prints the wall-time ratio. --kind arc: the circular-arc cross-section (geometry.hpp).
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <random>
#include <string>

#include "hasel/identify/identify.hpp"
#include "hasel/identify/synthetic.hpp"
#include "hasel/model/model_file.hpp"

using namespace hasel;
using Clock = std::chrono::steady_clock;

static double since(Clock::time_point t) {
  return std::chrono::duration<double>(Clock::now() - t).count();
}

static int eth_benchmark(double rate, bool baseline_full, std::string dir, bool reduce,
                         bool protocol_only, const std::string& kind) {
  if (dir.empty()) dir = std::string(HASEL_SHARED_DIR) + "/data/eth-peano-hasel-60g";
  dir += "/";
  auto mf =
      model::load_model_file(std::string(HASEL_SOURCE_DIR) + "/deploy/models/eth_peano_60g.json");
  if (kind == "arc") {
    // The circular-arc cross-section with the same film, area and springs; the rest lengths
    // start, as the file's do for the diamond, at the pouch's own l_v and l_h at rest.
    mf.params.kind = model::GeometryKind::kArc;
    mf.params.v.phi0_m = model::rest_length_lv(mf.params);
    mf.params.h.phi0_m = model::pouch_geometry(mf.params, 0.0).l_h;
    model::validate(mf.params, "eth_peano_60g.json with geometry.kind arc");
  } else if (kind != "diamond") {
    std::fprintf(stderr, "bench_identify: --kind must be diamond or arc, got '%s'\n", kind.c_str());
    return 2;
  }
  std::printf("geometry.kind %s, full-zip stroke %.2f mm\n", kind.c_str(),
              1e3 * model::HaselModel(mf.params, 0.06).full_zip_stroke());
  identify::PrepareOptions po;
  po.target_rate_Hz = rate;
  po.load_mass_kg = 0.060;
  std::vector<identify::PreparedExperiment> exps;
  auto t0 = Clock::now();
  for (const char* f :
       {"steps.csv", "sine_1Hz.csv", "sine_3Hz.csv", "sine_5Hz.csv", "sine_7Hz.csv"})
    exps.push_back(identify::load_experiment(dir + f, po));
  std::size_t n = 0;
  for (const auto& e : exps) n += e.size();
  std::printf("ETH data: 5 files, %zu samples at %.0f Hz, loaded in %.2f s\n", n,
              1.0 / exps[0].dt_s, since(t0));
  identify::ParamSpecs specs = identify::default_specs(mf.params);
  specs[static_cast<std::size_t>(identify::Param::kVPhi1)].free = false;  // one load mass
  specs[static_cast<std::size_t>(identify::Param::kHPhi1)].free = false;
  identify::IdentifyOptions now;  // the current defaults (as hasel identify)
  now.specs = specs;
  now.integrator.substeps = 1;
  now.num_threads = 2;
  now.cost_only_line_search = true;  // not the library default (identify.hpp)
  // The previous configuration: the same identification with the geometry (eq. 5 inverse,
  // C(q)) evaluated in the Jet type at every residual instead of solved in double and lifted
  // (and tabulated for the integrator's Newton iterations), and Ceres' cubic line search.
  identify::IdentifyOptions before = now;
  before.reuse_geometry = false;
  before.cost_only_line_search = false;  // and Jacobians at the line-search trials
  auto time_eval = [&](const identify::IdentifyOptions& o, bool force) {
    double best = 1e300;
    for (int r = 0; r < 3; ++r) {
      const auto t = Clock::now();
      if (force)
        identify::force_fit_cost(exps, mf.params, o, true);
      else
        identify::output_error_cost(exps, mf.params, o, true);
      best = std::min(best, since(t));
    }
    return best;
  };
  if (!protocol_only) {
    const double fb = time_eval(before, true), fn = time_eval(now, true);
    std::printf(
        "force-fit cost + Jacobian, 5 files, 10 free: previous configuration %.3f s, "
        "current %.3f s, ratio %.2fx\n",
        fb, fn, fb / fn);
    const double tb = time_eval(before, false), tn = time_eval(now, false);
    std::printf(
        "output-error cost + Jacobian, 5 files, 10 free: previous configuration %.3f s, "
        "current %.3f s, ratio %.2fx\n",
        tb, tn, tb / tn);
  }
  auto run = [&](identify::IdentifyOptions o, const char* name) {
    o.progress = [](const identify::Progress&) {};
    const auto t = Clock::now();
    const auto res = identify::identify(exps, mf.params, o);
    const double w = since(t);
    std::printf("%s identification, 5 files at %.0f Hz: %.1f s wall\n", name, rate, w);
    for (const auto& st : res.stages)
      std::printf("  stage %-24s starts %d iterations %3d  %.2f s (Jacobians %.2f s)\n",
                  st.name.c_str(), st.starts, st.iterations, st.time_s, st.jacobian_time_s);
    for (const auto& f : res.fits)
      std::printf("  %-60s fit force %7.2f %%  q %7.2f %%  i %7.2f %%\n", f.source.c_str(),
                  f.fit_force, f.fit_q, f.fit_i);
    return w;
  };
  // Protocol of the issue: fitted on steps.csv, held out the sines.
  {
    identify::IdentifyOptions o = now;
    o.progress = [](const identify::Progress& p) {
      if (p.iteration % 10 == 0)
        std::printf("    [%6.1f s] %-24s start %d/%d iteration %3d cost %.6g\n", p.elapsed_s,
                    p.stage.c_str(), p.start + 1, p.starts, p.iteration, p.cost);
    };
    o.reduce = reduce;
    const auto t = Clock::now();
    const auto res = identify::identify({exps[0]}, mf.params, o);
    std::printf("fitted on steps.csv: %.1f s wall, chi2_red %.3g\n", since(t), res.chi2_reduced);
    for (const auto& st : res.stages)
      std::printf("  stage %-24s starts %d iterations %3d  %.2f s\n", st.name.c_str(), st.starts,
                  st.iterations, st.time_s);
    for (const auto& pe : res.estimates)
      if (pe.free || !pe.fixed_reason.empty())
        std::printf("  %-22s % .5e +- %.2e  %s%s\n", pe.name.c_str(), pe.value, pe.sigma,
                    pe.note.c_str(),
                    pe.fixed_reason.empty() ? "" : ("fixed: " + pe.fixed_reason).c_str());
    for (const auto& c : res.active_constraints)
      std::printf("  active constraint: %s\n", c.c_str());
    for (const auto& r : res.reductions) std::printf("  reduction: %s\n", r.c_str());
    for (std::size_t k = 0; k < res.correlated.size(); ++k)
      std::printf("  correlated: %s %s %.4f\n", res.correlated[k].first.c_str(),
                  res.correlated[k].second.c_str(), res.correlated_rho[k]);
    for (const auto& n : res.notes) std::printf("  note: %s\n", n.c_str());
    const auto& pp = res.port;
    std::printf(
        "  port: fitted %d, g eps_r %.4g +- %.2g, C_par %.4g +- %.2g nF, G_leak %.3g +- %.2g nS, "
        "offset %.3g uA, current fit (measured q) %.2f %%\n",
        pp.fitted, pp.g_eps_r, pp.g_eps_r_sigma, pp.C_par_F * 1e9, pp.C_par_sigma * 1e9,
        pp.G_leak_S * 1e9, pp.G_leak_sigma * 1e9, pp.fitted ? pp.offset_A[0] * 1e6 : 0.0,
        pp.fitted ? pp.fit_i[0] : 0.0);
    for (const auto& d : res.drifts)
      std::printf(
          "  drift: d0 %.4g +- %.2g mm, d1 %.4g +- %.2g um/s (rest samples %.4g mm, %.4g um/s)\n",
          d.offset_m * 1e3, d.offset_sigma * 1e3, d.rate_m_per_s * 1e6, d.rate_sigma * 1e6,
          d.rest_offset_m * 1e3, d.rest_rate_m_per_s * 1e6);
    const auto& f = res.fits[0];
    std::printf("  %-14s fitted    force %7.2f %%  q %7.2f %%  i %7.2f %%  rms q %.1f um\n",
                "steps.csv", f.fit_force, f.fit_q, f.fit_i, f.rms_q_m * 1e6);
    const char* names[] = {"steps.csv", "sine_1Hz.csv", "sine_3Hz.csv", "sine_5Hz.csv",
                           "sine_7Hz.csv"};
    for (std::size_t e = 1; e < exps.size(); ++e) {
      identify::DriftEstimate d;
      d.offset_m = exps[e].baseline_offset_m;
      d.rate_m_per_s = exps[e].baseline_rate_m_per_s;
      const auto v =
          identify::evaluate_fit(res.params, exps[e], o.integrator, o.charge, &d, &res.port);
      std::printf("  %-14s held out  force %7.2f %%  q %7.2f %%  i %7.2f %%  rms q %.1f um\n",
                  names[e], v.fit_force, v.fit_q, v.fit_i, v.rms_q_m * 1e6);
    }
    if (protocol_only) return 0;
  }
  const double wn = run(now, "current");
  if (baseline_full) {
    const double wb = run(before, "previous");
    std::printf("full identification wall time: previous %.1f s, current %.1f s, ratio %.2fx\n", wb,
                wn, wb / wn);
  }
  return 0;
}

int main(int argc, char** argv) {
  std::setvbuf(stdout, nullptr, _IOLBF, 0);  // progress visible when redirected
  int substeps = 2, starts = 4;
  unsigned seed = 7;
  for (int a = 1; a < argc; ++a)
    if (!std::strcmp(argv[a], "--eth")) {
      double rate = 200;
      bool full = false;
      std::string dir;
      bool reduce = false, protocol_only = false;
      std::string kind = "diamond";
      for (int b = 1; b + 1 < argc; ++b) {
        if (!std::strcmp(argv[b], "--rate")) rate = std::atof(argv[b + 1]);
        if (!std::strcmp(argv[b], "--baseline-full")) full = std::atoi(argv[b + 1]) != 0;
        if (!std::strcmp(argv[b], "--dir")) dir = argv[b + 1];
        if (!std::strcmp(argv[b], "--reduce")) reduce = std::atoi(argv[b + 1]) != 0;
        if (!std::strcmp(argv[b], "--protocol-only")) protocol_only = std::atoi(argv[b + 1]) != 0;
        if (!std::strcmp(argv[b], "--kind")) kind = argv[b + 1];
      }
      return eth_benchmark(rate, full, dir, reduce, protocol_only, kind);
    }
  for (int a = 1; a + 1 < argc; a += 2) {
    if (!std::strcmp(argv[a], "--substeps")) substeps = std::atoi(argv[a + 1]);
    if (!std::strcmp(argv[a], "--starts")) starts = std::atoi(argv[a + 1]);
    if (!std::strcmp(argv[a], "--seed")) seed = static_cast<unsigned>(std::atoi(argv[a + 1]));
  }
  const model::ModelParams truth = identify::synthetic_truth();
  identify::SyntheticOptions so;
  auto t0 = Clock::now();
  const auto raw = identify::paper_design(truth, so);
  std::vector<identify::PreparedExperiment> exps;
  for (const auto& r : raw) exps.push_back(identify::prepare_experiment(r));
  std::printf("synthetic data: 9 experiments x %zu samples at %.0f Hz, generated in %.2f s\n",
              exps[0].size(), 1.0 / exps[0].dt_s, since(t0));

  identify::QuasiStaticOptions qs;
  qs.substeps = substeps;
  // Discretisation error of the reduced model against the CVODE truth (noise-free run).
  {
    identify::SyntheticOptions clean = so;
    clean.q_noise_m = clean.i_noise_A = clean.v_noise_V = 0;
    std::mt19937 rng(1);
    const auto e =
        identify::prepare_experiment(identify::synthetic_experiment(truth, 0.2, 5000, clean, rng));
    for (int s : {1, 2, 4, 8}) {
      identify::QuasiStaticOptions o;
      o.substeps = s;
      const auto tr = identify::simulate_quasi_static(truth, e.mass_kg, e.t, e.v, o);
      double mx = 0, rms = 0;
      for (std::size_t k = 0; k < e.size(); ++k) {
        mx = std::max(mx, std::abs(tr.q[k] - e.q[k]));
        rms += std::pow(tr.q[k] - e.q[k], 2);
      }
      std::printf(
          "quasi-static SDIRK3, %d substeps/sample: |q - q_cvode| max %.3g um, rms %.3g um\n", s,
          mx * 1e6, std::sqrt(rms / e.size()) * 1e6);
    }
  }

  // Gradients at a perturbed point.
  model::ModelParams start = truth;
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u(0.5, 1.5);
  std::vector<identify::Param> ids;
  for (int k = 0; k < identify::kNumCoefficients; ++k) {
    const auto id = static_cast<identify::Param>(k);
    identify::param_ref(start, id) *= u(rng);
    ids.push_back(id);
  }
  model::ModelParams near = truth;
  for (auto id : ids) identify::param_ref(near, id) *= 1.02;
  {
    auto tg = Clock::now();
    const auto ge = identify::output_error_gradient(exps, near, ids, true, 0, qs);
    const double te = since(tg);
    tg = Clock::now();
    const auto gf = identify::output_error_gradient(exps, near, ids, false, 1e-6, qs);
    const double tf = since(tg);
    double worst = 0;
    for (std::size_t k = 0; k < ge.size(); ++k) {
      const double rel = std::abs(ge[k] - gf[k]) / std::max(std::abs(ge[k]), 1e-300);
      worst = std::max(worst, rel);
      std::printf("  d cost / d %-20s exact % .6e   central FD % .6e   rel diff %.2e\n",
                  identify::param_name(ids[k]).c_str(), ge[k], gf[k], rel);
    }
    std::printf(
        "gradient of the 9-experiment output-error cost (12 parameters): exact %.3f s, "
        "central FD %.3f s (%.1fx), worst relative difference %.2e\n",
        te, tf, tf / te, worst);
  }

  identify::IdentifyOptions io;
  io.integrator = qs;
  io.starts = starts;
  io.fit_current = true;
  io.num_threads = 2;
  int last_iter = -1;
  std::string last_stage;
  io.progress = [&](const identify::Progress& p) {
    if (p.stage != last_stage || p.iteration % 10 == 0) {
      std::printf("  [%6.2f s] %-20s start %d/%d iter %3d cost %.6g\n", p.elapsed_s,
                  p.stage.c_str(), p.start + 1, p.starts, p.iteration, p.cost);
      last_stage = p.stage;
    }
    last_iter = p.iteration;
  };
  t0 = Clock::now();
  const auto res = identify::identify(exps, start, io);
  const double tid = since(t0);
  std::printf("identification (9 experiments, 12 free, %d starts, start +-50 %%): %.2f s\n", starts,
              tid);
  for (const auto& st : res.stages)
    std::printf(
        "  stage %-20s starts %d iterations %3d cost %.4g -> %.4g  %.2f s (%zu residuals)\n",
        st.name.c_str(), st.starts, st.iterations, st.initial_cost, st.final_cost, st.time_s,
        st.residuals);
  for (const auto& st : res.stages)
    std::printf(
        "    %-20s %d Jacobian evaluations %.2f s, %d residual evaluations %.2f s, linear solver "
        "%.2f s\n",
        st.name.c_str(), st.jacobian_evaluations, st.jacobian_time_s, st.residual_evaluations,
        st.residual_time_s, st.linear_solver_time_s);
  std::printf("  chi2_red %.3f, autocorrelation time %.2f\n", res.chi2_reduced,
              res.autocorrelation_time);
  double worst = 0;
  for (const auto& pe : res.estimates) {
    if (!pe.free) continue;
    const double tv = identify::param_ref(truth, pe.id);
    const double zs = (pe.value - tv) / pe.sigma;
    worst = std::max(worst, std::abs(zs));
    std::printf("  %-20s truth % .5e  est % .5e +- %.2e  (%+.2f sigma) %s\n", pe.name.c_str(), tv,
                pe.value, pe.sigma, zs, pe.note.c_str());
  }
  std::printf("  worst |error| %.2f sigma\n", worst);
  for (const auto& f : res.fits)
    std::printf("  %-32s fit force %.2f %%  q %.2f %%  i %.2f %%\n", f.source.c_str(), f.fit_force,
                f.fit_q, f.fit_i);
  return 0;
}
