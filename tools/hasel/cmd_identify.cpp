// hasel identify: fit the model's coefficients (paper eq. 33) to experiment CSVs, print the
// estimates with standard errors and the fit per experiment, write a fitted model file and one
// figure per experiment beside it (<out>.fit_<k>_<source>.png/.svg: measured vs the initial and
// the identified model; --no-plot: none).
// Method: common/identify/README.md.
#include <chrono>
#include <cmath>
#include <filesystem>
#include <cstdio>
#include <iostream>
#include <memory>
#include <sstream>
#include <stdexcept>

#include "commands.hpp"
#include "plot_figures.hpp"
#include "hasel/identify/identify.hpp"
#include "hasel/model/model_file.hpp"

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
  int substeps = 2;
  int threads = 2;
  bool no_force = false, no_output_error = false, fit_current = false, quiet = false;
  bool no_plot = false;
  std::string charge = "voltage";
};

std::vector<std::string> split_list(const std::vector<std::string>& items) {
  std::vector<std::string> out;
  for (const auto& s : items) {
    std::stringstream ss(s);
    std::string part;
    while (std::getline(ss, part, ','))
      if (!part.empty()) out.push_back(part);
  }
  return out;
}

void run_identify(const IdentifyArgs& a) {
  const model::ModelFile mf = model::load_model_file(a.model_path);
  identify::PrepareOptions po;
  po.target_rate_Hz = a.rate_Hz;
  po.load_mass_kg = a.mass_kg;
  po.t_begin_s = a.t_begin_s;
  po.t_end_s = a.t_end_s;
  std::vector<identify::PreparedExperiment> exps;
  for (const auto& path : a.data) {
    exps.push_back(identify::load_experiment(path, po));
    const auto& e = exps.back();
    std::printf("%s: %zu samples at %.0f Hz (decimated x%d), m = %.3f kg, %zu native laser samples "
                "masked, noise q %.2g m, i %.2g A, current offset %.3g A\n",
                path.c_str(), e.size(), 1.0 / e.dt_s, e.decimation, e.mass_kg, e.native_masked,
                e.sigma_q_m, e.sigma_i_A, e.current_offset_A);
  }

  identify::IdentifyOptions o;
  identify::ParamSpecs specs = identify::default_specs(mf.params);
  for (const auto& n : split_list(a.free)) specs[static_cast<std::size_t>(identify::parse_param(n))].free = true;
  for (const auto& n : split_list(a.fix)) specs[static_cast<std::size_t>(identify::parse_param(n))].free = false;
  for (const auto& b : a.bounds) {
    const auto eq = b.find('='), colon = b.find(':');
    if (eq == std::string::npos || colon == std::string::npos || colon < eq)
      throw std::runtime_error("--bound '" + b + "': expected name=lower:upper (empty side: none)");
    auto& sp = specs[static_cast<std::size_t>(identify::parse_param(b.substr(0, eq)))];
    const std::string lo = b.substr(eq + 1, colon - eq - 1), hi = b.substr(colon + 1);
    sp.lower = lo.empty() ? -INFINITY : std::stod(lo);
    sp.upper = hi.empty() ? INFINITY : std::stod(hi);
  }
  o.specs = specs;
  o.force_stage = !a.no_force;
  o.output_error_stage = !a.no_output_error;
  o.fit_current = a.fit_current;
  if (a.charge == "current") o.charge = identify::ChargeSource::kCurrent;
  else if (a.charge != "voltage") throw std::runtime_error("--charge must be voltage or current");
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
  std::printf("\nestimates (standard errors scaled by max(1, chi2_red = %.3g) x autocorrelation "
              "time %.3g):\n",
              res.chi2_reduced, res.autocorrelation_time);
  std::printf("  %-20s %14s %14s %12s  %s\n", "parameter", "start", "estimate", "+- std err", "note");
  for (const auto& pe : res.estimates) {
    if (!pe.free) continue;
    std::printf("  %-20s % 14.6g % 14.6g %12.3g  %s\n", pe.name.c_str(), pe.start, pe.value,
                pe.sigma, pe.note.c_str());
  }
  std::printf("\nfit %% = 100 (1 - ||y - yhat|| / ||y - mean y||):\n");
  std::printf("  %-48s %8s %8s %8s %8s\n", "experiment", "m [kg]", "force", "q", "i");
  for (const auto& f : res.fits)
    std::printf("  %-48s %8.3f %8.2f %8.2f %8.2f\n", f.source.c_str(), f.mass_kg, f.fit_force,
                f.fit_q, f.fit_i);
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
  model::validate(out.params, a.out);
  model::save_model_file(out, a.out);
  std::printf("\nwrote %s (%.1f s)\n", a.out.c_str(), res.total_time_s);
  if (!a.no_plot) {
    const std::string stem = (std::filesystem::path(a.out).parent_path() /
                              std::filesystem::path(a.out).stem()).string();
    for (const auto& png : write_identification_figures(exps, mf.params, res.params, stem + ".fit_"))
      std::printf("wrote %s (+ .svg, .csv)\n", png.c_str());
  }
}

}  // namespace

void register_identify(CLI::App& app) {
  auto a = std::make_shared<IdentifyArgs>();
  auto* sub = app.add_subcommand("identify", "fit the model's coefficients to experiments");
  sub->add_option("--model,-m", a->model_path, "initial model file")->required()->check(CLI::ExistingFile);
  sub->add_option("--data,-d", a->data, "experiment CSV (repeat for several)")->required();
  sub->add_option("--out,-o", a->out, "fitted model file to write")->required();
  sub->add_option("--mass", a->mass_kg, "load mass [kg] for every file (default: .meta.json)");
  sub->add_option("--rate", a->rate_Hz, "decimate to at most this rate [Hz] (0: native)");
  sub->add_option("--t-begin", a->t_begin_s, "use samples from this time [s]");
  sub->add_option("--t-end", a->t_end_s, "use samples before this time [s]");
  sub->add_option("--free", a->free, "also estimate these (comma list: r_ohm,A_m2,eps_r,...)");
  sub->add_option("--fix", a->fix, "hold these at the model file's value (comma list)");
  sub->add_option("--bound", a->bounds, "name=lower:upper (SI; repeatable)");
  sub->add_option("--starts", a->starts, "multi-start count of the force fit");
  sub->add_option("--seed", a->seed, "seed of the multi-start");
  sub->add_option("--max-iterations", a->max_iterations, "per stage and start");
  sub->add_option("--substeps", a->substeps, "integrator steps per sample (output error)");
  sub->add_option("--threads", a->threads, "threads for Ceres");
  sub->add_option("--charge", a->charge, "force fit charge: voltage (Q = C v) | current (integrated i)");
  sub->add_flag("--no-force", a->no_force, "skip the force fit (output error with multi-start)");
  sub->add_flag("--no-output-error", a->no_output_error, "force fit only");
  sub->add_flag("--fit-current", a->fit_current, "output error also fits the current i");
  sub->add_flag("--quiet,-q", a->quiet, "no progress lines");
  sub->add_flag("--no-plot", a->no_plot, "do not draw the measured-vs-model figures");
  sub->callback([a] { run_identify(*a); });
}

}  // namespace hasel::cli
