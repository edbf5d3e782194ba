// hasel identify: fit the model's coefficients (paper eq. 33) to experiment CSVs, print the
// estimates with standard errors and the fit per experiment, write a fitted model file and one
// figure per experiment beside it (<out>.fit_<k>_<source>.png/.svg: measured vs the initial and
// the identified model; --no-plot: none).
// Method: common/identify/README.md.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <memory>
#include <sstream>
#include <stdexcept>

#include "commands.hpp"
#include "hasel/identify/identify.hpp"
#include "hasel/model/model_file.hpp"
#include "hasel/service/option_checks.hpp"
#include "plot_figures.hpp"

namespace hasel::cli {
namespace {

struct IdentifyArgs {
  std::string model_path;
  std::vector<std::string> data;
  std::string out;
  double mass_kg = 0;
  double rate_Hz = 500;
  double t_begin_s = 0, t_end_s = 0;
  std::vector<std::string> free, fix, bounds;
  int starts = 6;
  unsigned seed = 1;
  int max_iterations = 100;
  int substeps = 1;
  int threads = 2;
  bool no_force = false, no_output_error = false, fit_current = false, quiet = false;
  bool no_plot = false;
  bool no_admissible = false, no_drift = false, no_split = false, reduce = false;
  double max_relative_sigma = 0.2;
  std::string port = "current";
  std::vector<std::string> validate;
  std::string charge = "voltage";
};

/// A number of a --bound (finite or +-inf; NaN and trailing garbage are rejected).
double bound_number(const std::string& option, const std::string& text) {
  std::size_t used = 0;
  double x = 0;
  try {
    x = std::stod(text, &used);
  } catch (const std::exception&) {
    used = 0;
  }
  if (used != text.size() || used == 0 || std::isnan(x))
    throw std::runtime_error("--bound '" + option + "': '" + text + "' is not a number");
  return x;
}

/// CLI11 validator: the value is a finite number (rejects nan and inf).
const CLI::Validator kFinite(
    [](std::string& s) -> std::string {
      try {
        std::size_t used = 0;
        const double x = std::stod(s, &used);
        if (used == s.size() && std::isfinite(x)) return {};
      } catch (const std::exception&) {
      }
      return "must be a finite number, got '" + s + "'";
    },
    "FINITE");

void print_prepared(const std::string& path, const identify::PreparedExperiment& e) {
  std::printf(
      "%s: %zu samples at %.0f Hz (decimated x%d), m = %.3f kg, %zu native laser samples "
      "masked, noise q %.2g m, i %.2g A, current offset %.3g A\n",
      path.c_str(), e.size(), 1.0 / e.dt_s, e.decimation, e.mass_kg, e.native_masked, e.sigma_q_m,
      e.sigma_i_A, e.current_offset_A);
  std::printf(
      "  voltage monitor offset %.3g V%s; q baseline at rest (%zu samples) %.4g mm + "
      "%.4g um/s (t - t0); current peak %.3g mA\n",
      e.voltage_offset_V, e.has_voltage_command ? " (subtracted)" : " (no v_cmd_V column)",
      e.baseline_samples, e.baseline_offset_m * 1e3, e.baseline_rate_m_per_s * 1e6,
      e.current_peak_A * 1e3);
}

void run_identify(const IdentifyArgs& a) {
  const model::ModelFile mf = model::load_model_file(a.model_path);
  identify::PrepareOptions po;
  po.target_rate_Hz = a.rate_Hz;
  po.load_mass_kg = a.mass_kg;
  po.t_begin_s = a.t_begin_s;
  po.t_end_s = a.t_end_s;
  identify::IdentifyOptions o;
  identify::ParamSpecs specs = identify::default_specs(mf.params);
  for (const auto& n : checks::split_commas(a.free))
    specs[static_cast<std::size_t>(identify::parse_param(n))].free = true;
  for (const auto& n : checks::split_commas(a.fix))
    specs[static_cast<std::size_t>(identify::parse_param(n))].free = false;
  for (const auto& b : a.bounds) {
    const auto eq = b.find('='), colon = b.find(':');
    if (eq == std::string::npos || colon == std::string::npos || colon < eq)
      throw std::runtime_error("--bound '" + b + "': expected name=lower:upper (empty side: none)");
    auto& sp = specs[static_cast<std::size_t>(identify::parse_param(b.substr(0, eq)))];
    const std::string lo = b.substr(eq + 1, colon - eq - 1), hi = b.substr(colon + 1);
    sp.user_bound = true;
    sp.lower = lo.empty() ? -INFINITY : bound_number(b, lo);
    sp.upper = hi.empty() ? INFINITY : bound_number(b, hi);
    if (!(sp.lower < sp.upper))
      throw std::runtime_error("--bound '" + b +
                               "': the lower bound must be below the upper bound");
  }
  std::vector<identify::PreparedExperiment> exps;
  for (const auto& path : a.data) {
    exps.push_back(identify::load_experiment(path, po));
    const auto& e = exps.back();
    print_prepared(path, e);
  }

  o.specs = specs;
  o.admissible = !a.no_admissible;
  o.fit_drift = !a.no_drift;
  o.split_at_rest = !a.no_split;
  o.reduce = a.reduce;
  o.max_relative_sigma = a.max_relative_sigma;
  o.port = a.port == "none"    ? identify::PortMode::kNone
           : a.port == "joint" ? identify::PortMode::kJoint
                               : identify::PortMode::kCurrent;
  o.force_stage = !a.no_force;
  o.output_error_stage = !a.no_output_error;
  o.fit_current = a.fit_current;
  if (a.charge == "current")
    o.charge = identify::ChargeSource::kCurrent;
  else if (a.charge != "voltage")
    throw std::runtime_error("--charge must be voltage or current");
  o.starts = a.starts;
  o.seed = a.seed;
  o.max_iterations = a.max_iterations;
  o.integrator.substeps = a.substeps;
  o.num_threads = a.threads;
  std::string last_stage;
  int last_start = -1;
  double last_print = -1;
  o.progress = [&](const identify::Progress& p) {
    if (a.quiet) return;
    if (p.stage == last_stage && p.start == last_start && p.elapsed_s - last_print < 1.0) return;
    std::printf("  [%7.2f s] %-20s start %d/%d  iteration %3d  cost %.6g\n", p.elapsed_s,
                p.stage.c_str(), p.start + 1, p.starts, p.iteration, p.cost);
    std::fflush(stdout);
    last_stage = p.stage;
    last_start = p.start;
    last_print = p.elapsed_s;
  };

  const auto res = identify::identify(exps, mf.params, o);

  std::printf("\nstages:\n");
  for (const auto& st : res.stages)
    std::printf("  %-20s starts %d  iterations %3d  cost %.6g -> %.6g  %.2f s\n", st.name.c_str(),
                st.starts, st.iterations, st.initial_cost, st.final_cost, st.time_s);
  std::printf(
      "\nestimates (standard errors scaled by max(1, chi2_red = %.3g) x autocorrelation "
      "time %.3g):\n",
      res.chi2_reduced, res.autocorrelation_time);
  std::printf("  %-20s %14s %14s %12s  %s\n", "parameter", "start", "estimate", "+- std err",
              "note");
  for (const auto& pe : res.estimates) {
    if (!pe.free) continue;
    std::printf("  %-20s % 14.6g % 14.6g %12.3g  %s\n", pe.name.c_str(), pe.start, pe.value,
                pe.sigma, pe.note.c_str());
  }
  if (!res.reductions.empty()) {
    std::printf("\nreduced to an identifiable set (relative standard error <= %.0f %%):\n",
                100 * a.max_relative_sigma);
    for (const auto& r : res.reductions) std::printf("  %s\n", r.c_str());
  }
  std::printf("\nactive constraints at the optimum:%s\n",
              res.active_constraints.empty() ? " none" : "");
  for (const auto& c : res.active_constraints) std::printf("  %s\n", c.c_str());
  if (!res.correlated.empty()) {
    std::printf("\nstrongly correlated pairs (|rho| > 0.9):\n");
    for (std::size_t k = 0; k < res.correlated.size(); ++k)
      std::printf("  %-20s %-20s % .4f\n", res.correlated[k].first.c_str(),
                  res.correlated[k].second.c_str(), res.correlated_rho[k]);
  }
  if (res.port.fitted) {
    const auto& p = res.port;
    std::printf(
        "\nelectrical port from the current (%zu samples): g eps_r %.4g +- %.2g, eps_r %.4g, "
        "monitor gain %.4g%s, C_par %.4g +- %.2g nF, G_leak %.3g +- %.2g nS\n",
        p.samples, p.g_eps_r, p.g_eps_r_sigma, p.eps_r, p.gain,
        p.gain_assumed ? " (assumed)" : " (from eps_r of the mechanics)", p.C_par_F * 1e9,
        p.C_par_sigma * 1e9, p.G_leak_S * 1e9, p.G_leak_sigma * 1e9);
  }
  std::printf("\nbaseline drift (output error: q_meas = q_model + d0 + d1 (t - t0)):\n");
  for (std::size_t e = 0; e < res.drifts.size(); ++e) {
    const auto& d = res.drifts[e];
    std::printf(
        "  %-48s d0 %.4g +- %.2g mm, d1 %.4g +- %.2g um/s (rest samples: %.4g mm, %.4g um/s)\n",
        exps[e].source.c_str(), d.offset_m * 1e3, d.offset_sigma * 1e3, d.rate_m_per_s * 1e6,
        d.rate_sigma * 1e6, d.rest_offset_m * 1e3, d.rest_rate_m_per_s * 1e6);
  }
  std::printf("\nfit %% = 100 (1 - ||y - yhat|| / ||y - mean y||):\n");
  std::printf("  %-48s %-10s %8s %8s %8s %8s %10s\n", "experiment", "role", "m [kg]", "force", "q",
              "i", "rms q [um]");
  for (const auto& f : res.fits)
    std::printf("  %-48s %-10s %8.3f %8.2f %8.2f %8.2f %10.1f\n", f.source.c_str(), "fitted",
                f.mass_kg, f.fit_force, f.fit_q, f.fit_i, f.rms_q_m * 1e6);
  std::vector<identify::ExperimentFit> held_out;
  for (const auto& path : a.validate) {
    const auto e = identify::load_experiment(path, po);
    // Held-out files: the baseline drift and the current offset are a file's own; they are
    // taken from its rest samples (drift) and its own median offset, not fitted.
    identify::DriftEstimate d;
    d.offset_m = e.baseline_offset_m;
    d.rate_m_per_s = e.baseline_rate_m_per_s;
    const auto f =
        identify::evaluate_fit(res.params, e, o.integrator, o.charge, &d, &res.port, 0.0);
    held_out.push_back(f);
    std::printf("  %-48s %-10s %8.3f %8.2f %8.2f %8.2f %10.1f\n", f.source.c_str(), "held out",
                f.mass_kg, f.fit_force, f.fit_q, f.fit_i, f.rms_q_m * 1e6);
  }
  if (!res.notes.empty()) {
    std::printf("\nnot identifiable / notes:\n");
    for (const auto& n : res.notes) std::printf("  %s\n", n.c_str());
  }

  model::ModelFile out = mf;  // keeps the effects (extensions) verbatim
  out.params = res.params;
  std::ostringstream d;
  d << "fitted by hasel identify from " << a.model_path << " on";
  for (const auto& p : a.data) d << " " << p;
  d << " (fit q %:";
  for (const auto& f : res.fits) d << " " << std::round(f.fit_q * 100) / 100;
  d << ")";
  out.description = d.str();
  nlohmann::json id;
  id["data"] = a.data;
  id["held_out"] = a.validate;
  id["chi2_reduced"] = res.chi2_reduced;
  id["autocorrelation_time"] = res.autocorrelation_time;
  id["admissible_parametrisation"] = o.admissible;
  id["active_constraints"] = res.active_constraints;
  id["reductions"] = res.reductions;
  nlohmann::json params = nlohmann::json::object();
  for (const auto& pe : res.estimates) {
    if (!pe.free && pe.fixed_reason.empty()) continue;
    nlohmann::json q;
    q["value"] = pe.value;
    if (pe.free) {
      q["std_error"] = std::isfinite(pe.sigma) ? nlohmann::json(pe.sigma) : nlohmann::json("inf");
      if (std::isfinite(pe.sigma))
        q["ci95"] = {pe.value - 1.959964 * pe.sigma, pe.value + 1.959964 * pe.sigma};
      q["identifiable"] = pe.identifiable;
      if (!pe.note.empty()) q["note"] = pe.note;
    } else {
      q["fixed"] = pe.fixed_reason;
    }
    params[pe.name] = q;
  }
  id["parameters"] = params;
  nlohmann::json corr = nlohmann::json::array();
  for (std::size_t k = 0; k < res.correlated.size(); ++k)
    corr.push_back({{"a", res.correlated[k].first},
                    {"b", res.correlated[k].second},
                    {"rho", res.correlated_rho[k]}});
  id["correlated_pairs"] = corr;
  if (res.port.fitted) {
    const auto& p = res.port;
    id["port"] = {{"g_eps_r", p.g_eps_r},
                  {"g_eps_r_std_error", p.g_eps_r_sigma},
                  {"eps_r", p.eps_r},
                  {"monitor_gain", p.gain},
                  {"monitor_gain_assumed", p.gain_assumed},
                  {"C_par_F", p.C_par_F},
                  {"C_par_std_error_F", p.C_par_sigma},
                  {"G_leak_S", p.G_leak_S},
                  {"G_leak_std_error_S", p.G_leak_sigma},
                  {"current_offset_A", p.offset_A}};
  }
  nlohmann::json fits = nlohmann::json::array();
  for (std::size_t e = 0; e < res.fits.size(); ++e) {
    const auto& f = res.fits[e];
    const auto& dr = res.drifts[e];
    fits.push_back({{"file", f.source},
                    {"role", "fitted"},
                    {"fit_force_pct", f.fit_force},
                    {"fit_q_pct", f.fit_q},
                    {"fit_i_pct", f.fit_i},
                    {"rms_q_m", f.rms_q_m},
                    {"drift_offset_m", dr.offset_m},
                    {"drift_rate_m_per_s", dr.rate_m_per_s},
                    {"drift_offset_std_error_m", dr.offset_sigma},
                    {"drift_rate_std_error_m_per_s", dr.rate_sigma}});
  }
  for (const auto& f : held_out)
    fits.push_back({{"file", f.source},
                    {"role", "held out"},
                    {"fit_force_pct", f.fit_force},
                    {"fit_q_pct", f.fit_q},
                    {"fit_i_pct", f.fit_i},
                    {"rms_q_m", f.rms_q_m}});
  id["fits"] = fits;

  model::validate(out.params, a.out);
  // The model file plus an "identification" section (ignored by the loader, kept for the
  // user: standard errors, 95 % intervals, correlated pairs, fixed parameters, fits).
  nlohmann::json j = model::to_json(out);
  j["identification"] = id;
  {
    std::ofstream f(a.out);
    if (!f) throw std::runtime_error(a.out + ": cannot write model file");
    f << j.dump(2) << "\n";
    if (!f) throw std::runtime_error(a.out + ": write failed");
  }
  model::load_model_file(a.out);  // round trip: what was written is a valid model file
  std::printf("\nwrote %s (%.1f s)\n", a.out.c_str(), res.total_time_s);
  if (!a.no_plot) {
    const std::string stem =
        (std::filesystem::path(a.out).parent_path() / std::filesystem::path(a.out).stem()).string();
    for (const auto& png :
         write_identification_figures(exps, mf.params, res.params, stem + ".fit_"))
      std::printf("wrote %s (+ .svg, .csv)\n", png.c_str());
  }
}

}  // namespace

void register_identify(CLI::App& app) {
  auto a = std::make_shared<IdentifyArgs>();
  auto* sub = app.add_subcommand("identify", "fit the model's coefficients to experiments");
  sub->add_option("--model,-m", a->model_path, "initial model file")
      ->required()
      ->check(CLI::ExistingFile);
  sub->add_option("--data,-d", a->data, "experiment CSV (repeat for several)")->required();
  sub->add_option("--out,-o", a->out, "fitted model file to write")->required();
  sub->add_option("--mass", a->mass_kg, "load mass [kg] for every file (default: .meta.json)")
      ->check(CLI::PositiveNumber & kFinite);
  sub->add_option("--rate", a->rate_Hz, "decimate to at most this rate [Hz] (0: native)")
      ->check(CLI::NonNegativeNumber & kFinite);
  auto* tb = sub->add_option("--t-begin", a->t_begin_s, "use samples from this time [s]")
                 ->check(CLI::NonNegativeNumber & kFinite);
  auto* te = sub->add_option("--t-end", a->t_end_s, "use samples before this time [s]")
                 ->check(CLI::PositiveNumber & kFinite);
  sub->add_option("--free", a->free, "also estimate these (comma list: r_ohm,A_m2,eps_r,...)");
  sub->add_option("--fix", a->fix, "hold these at the model file's value (comma list)");
  sub->add_option("--bound", a->bounds, "name=lower:upper (SI; repeatable)");
  sub->add_option("--starts", a->starts, "multi-start count of the force fit")
      ->check(CLI::Range(1, 1000));
  sub->add_option("--seed", a->seed, "seed of the multi-start");
  sub->add_option("--max-iterations", a->max_iterations, "per stage and start")
      ->check(CLI::Range(1, 100000));
  sub->add_option("--substeps", a->substeps, "integrator steps per sample (output error)")
      ->check(CLI::Range(1, 64));
  sub->add_option("--threads", a->threads, "threads for Ceres")->check(CLI::Range(1, 256));
  sub->add_flag("--no-force", a->no_force, "skip the force fit (output error with multi-start)");
  sub->add_flag("--no-output-error", a->no_output_error, "force fit only");
  sub->add_flag("--fit-current", a->fit_current, "output error also fits the current i");
  sub->add_flag("--quiet,-q", a->quiet, "no progress lines");
  sub->add_flag("--no-plot", a->no_plot, "do not draw the measured-vs-model figures");
  sub->add_option("--validate", a->validate,
                  "held-out experiment CSV: fit printed, not fitted (repeatable)");
  sub->add_option("--port", a->port,
                  "electrical port from the current: current (eps_r from i, monitor gain 1) | "
                  "joint (eps_r free in the mechanics, gain reported) | none")
      ->check(CLI::IsMember({"current", "joint", "none"}));
  sub->add_flag(
      "--no-admissible", a->no_admissible,
      "plain coefficients instead of the end-of-range parametrisation (may be non-passive)");
  sub->add_flag("--no-drift", a->no_drift, "no baseline drift term in the output error");
  sub->add_flag("--no-split", a->no_split, "simulate each record in one piece (no rest splits)");
  sub->add_flag("--reduce", a->reduce,
                "fix, one at a time, the parameter with the largest relative standard error until "
                "all are below --max-rel-se");
  sub->add_option("--max-rel-se", a->max_relative_sigma,
                  "relative standard error limit of --reduce")
      ->check(CLI::PositiveNumber & kFinite);
  sub->add_option("--charge", a->charge,
                  "force fit charge: voltage (Q = C v) | current (integrated i)")
      ->check(CLI::IsMember({"voltage", "current"}));
  sub->callback([a, tb, te] {
    if (tb->count() > 0 && te->count() > 0 && !(a->t_end_s > a->t_begin_s))
      throw CLI::ValidationError("--t-end", "must be later than --t-begin (" +
                                                std::to_string(a->t_begin_s) + " s), got " +
                                                std::to_string(a->t_end_s) + " s");
    run_identify(*a);
  });
}

}  // namespace hasel::cli
