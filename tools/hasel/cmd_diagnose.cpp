// hasel diagnose: simulate the model with each experiment's measured voltage, locate where the
// residuals sit, name the catalogue effect that explains them, write the augmented model file and
// a report (report.json, report.md, one figure per experiment: PNG + SVG; --no-plot: none). Method:
// common/discrepancy/README.md.
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <memory>
#include <set>
#include <stdexcept>

#include "commands.hpp"
#include "hasel/discrepancy/diagnose.hpp"
#include "hasel/discrepancy/gaps.hpp"
#include "hasel/identify/experiment_data.hpp"
#include "hasel/model/model_file.hpp"
#include "hasel/service/option_checks.hpp"

namespace hasel::cli {
namespace {

struct DiagnoseArgs {
  std::string model_path, out;
  std::vector<std::string> data, holdout, refit, candidates;
  double mass_kg = 0, rate_Hz = 0, fit_rate_Hz = 0, t_begin_s = 0, t_end_s = 0;
  bool no_current = false, quiet = false, no_plot = false;
  double tolerance_q_m = 0, tolerance_i_A = 0, min_contribution_sigma = 0.5, max_rel_se = 0.3;
  double vote_share = 0.3;
  bool no_channel_vote = false;
  int rounds = 2, max_iterations = 40, threads = 2, substeps = 2;
  int max_gap_rows = 10;
};

void run_diagnose(const DiagnoseArgs& a) {
  const model::ModelFile mf = model::load_model_file(a.model_path);
  identify::PrepareOptions po;
  po.target_rate_Hz = a.rate_Hz;
  po.load_mass_kg = a.mass_kg;
  po.t_begin_s = a.t_begin_s;
  po.t_end_s = a.t_end_s;
  std::vector<identify::PreparedExperiment> fit, hold;
  std::map<std::string, std::vector<discrepancy::LoadEvent>> loads;
  std::map<std::string, std::vector<std::pair<double, double>>> gaps;
  std::vector<std::string> data_notes;
  std::set<std::string> held_input;
  auto load = [&](const std::string& path, std::vector<identify::PreparedExperiment>& into,
                  const char* role) {
    io::Experiment raw;
    try {
      raw = io::read_experiment(path);
    } catch (const io::CsvError& ex) {
      throw identify::DataError(ex.what());
    }
    // V between samples: linear (default) or held (hasel experiment's records).
    bool input_hold = false;
    if (raw.meta.contains("v_between_samples")) {
      const auto& h = raw.meta["v_between_samples"];
      if (!h.is_string() || (h != "hold" && h != "linear"))
        throw identify::DataError(io::meta_path_for(path) +
                                  ": key 'v_between_samples': \"hold\" or \"linear\", got " +
                                  h.dump());
      input_hold = h == "hold";
    }
    // Rows lost by the recorder: short gaps filled (and masked), long ones split (gaps.hpp).
    discrepancy::GapOptions go;
    go.max_fill_rows = a.max_gap_rows;
    go.t_begin_s = po.t_begin_s;
    go.t_end_s = po.t_end_s;
    go.min_segment_rows = po.min_samples;
    const auto rep = discrepancy::repair_gaps(raw, go);
    if (!rep.note.empty()) {
      data_notes.push_back(rep.note);
      std::printf("%s\n", rep.note.c_str());
    }
    for (std::size_t s = 0; s < rep.segments.size(); ++s) {
      const auto& seg = rep.segments[s];
      into.push_back(identify::prepare_experiment(seg, po));
      const auto& e = into.back();
      // A held input is the record's own sampling: block means of it are no held input.
      if (input_hold && e.decimation > 1)
        throw identify::DataError(
            path + ": v_between_samples \"hold\" (" + io::meta_path_for(path) +
            ") is read at the record's own rate, which --rate would block-average: leave --rate "
            "at 0 (native)");
      const auto ev = discrepancy::load_events(seg);
      if (!ev.empty()) loads[e.source] = ev;
      if (!rep.filled[s].empty()) gaps[e.source] = rep.filled[s];
      if (input_hold) held_input.insert(e.source);
      std::printf(
          "%s (%s): %zu samples at %.0f Hz, m = %.3f kg, %zu native laser samples masked, "
          "noise q %.2g m, i %.2g A, %zu load changes\n",
          e.source.c_str(), role, e.size(), 1.0 / e.dt_s, e.mass_kg, e.native_masked, e.sigma_q_m,
          e.sigma_i_A, ev.size());
    }
    std::fflush(stdout);
  };
  for (const auto& p : a.data) load(p, fit, "fit");
  for (const auto& p : a.holdout) load(p, hold, "held out");
  discrepancy::DiagnoseOptions o;
  o.use_current = !a.no_current;
  for (const auto& n : checks::split_commas(a.refit))
    o.refit_nominal.push_back(identify::parse_param(n));
  for (const auto& n : checks::split_commas(a.candidates))
    o.candidates.push_back(discrepancy::parse_effect(n));
  o.load_events = loads;
  o.filled_gaps = gaps;
  o.data_notes = data_notes;
  o.input_hold = held_input;
  o.fit_rate.rate_Hz = a.fit_rate_Hz;
  o.max_rounds = a.rounds;
  o.max_iterations = a.max_iterations;
  o.num_threads = a.threads;
  o.integrator.substeps = a.substeps;
  o.tolerance_q_m = a.tolerance_q_m;
  o.tolerance_i_A = a.tolerance_i_A;
  o.min_contribution_sigma = a.min_contribution_sigma;
  o.max_rel_se = a.max_rel_se;
  o.vote_share = a.vote_share;
  o.channel_vote = !a.no_channel_vote;
  if (!a.quiet)
    o.progress = [](const std::string& s) {
      std::printf("%s\n", s.c_str());
      std::fflush(stdout);
    };
  const auto d = discrepancy::diagnose(mf, fit, hold, o);
  if (a.no_plot) {  // write_report without the figures
    std::filesystem::create_directories(a.out);
    std::ofstream(a.out + "/report.json") << discrepancy::report_json(d).dump(2) << "\n";
    std::ofstream(a.out + "/report.md") << discrepancy::report_markdown(d);
    if (!d.effects.empty())
      model::save_model_file(discrepancy::augmented_model(mf, d), a.out + "/augmented_model.json");
  } else {
    discrepancy::write_report(mf, d, a.out);
  }
  std::printf("\nverdict: %s", d.verdict.c_str());
  for (const auto& e : d.effects) std::printf(" %s", e.c_str());
  std::printf("\n%s\n", d.suggestion.c_str());
  for (const auto& R : d.experiments)
    std::printf("  %-50s %-9s fit q %7.2f -> %7.2f %%  i %7.2f -> %7.2f %%\n", R.source.c_str(),
                R.holdout ? "held out" : "fit", R.nominal.fit_q, R.augmented.fit_q, R.nominal.fit_i,
                R.augmented.fit_i);
  std::printf("wrote %s/report.json, report.md%s%s (%.1f s)\n", a.out.c_str(),
              a.no_plot ? "" : ", figures plot_*.png/.svg",
              d.effects.empty() ? "" : ", augmented_model.json", d.seconds);
}

}  // namespace

void register_diagnose(CLI::App& app) {
  auto a = std::make_shared<DiagnoseArgs>();
  auto* sub = app.add_subcommand("diagnose", "locate, name and add a model discrepancy");
  sub->add_option("--model,-m", a->model_path, "model file (its effects are the baseline)")
      ->required()
      ->check(CLI::ExistingFile);
  sub->add_option("--data,-d", a->data, "experiment CSV to fit (repeat)")->required();
  sub->add_option("--holdout", a->holdout, "held-out experiment CSV for validation (repeat)");
  sub->add_option("--out,-o", a->out, "output directory")->required();
  sub->add_option("--mass", a->mass_kg, "load mass [kg] (default: .meta.json)")
      ->check(checks::kPositive);
  sub->add_option("--rate", a->rate_Hz,
                  "load: block-average to at most this rate [Hz] (0: native, default)")
      ->check(checks::kNonNegative);
  sub->add_option(
         "--fit-rate", a->fit_rate_Hz,
         "fit at most this rate [Hz] (0: chosen per record and validated on the nominal model; "
         "-1: the loaded rate)")
      ->check(checks::kFitRate);
  sub->add_option("--t-begin", a->t_begin_s, "use samples from this time [s]")
      ->check(checks::kNonNegative);
  sub->add_option("--t-end", a->t_end_s, "use samples before this time [s]")
      ->check(checks::kPositive);
  sub->add_option("--max-gap", a->max_gap_rows,
                  "fill gaps of up to this many lost rows by interpolation (masked from the fit); "
                  "a longer gap splits the record into segments")
      ->capture_default_str()
      ->check(CLI::Range(0, 100000));
  sub->add_option("--refit", a->refit, "nominal parameters refitted with each effect (comma list)");
  sub->add_option("--candidates", a->candidates, "effects to try (comma list; default: all)");
  sub->add_option("--rounds", a->rounds, "rounds (a second round looks for a second effect)")
      ->check(CLI::Range(1, 10));
  sub->add_option("--max-iterations", a->max_iterations, "per candidate fit and start")
      ->check(CLI::Range(1, 100000));
  sub->add_option("--substeps", a->substeps, "integrator steps per sample")
      ->check(CLI::Range(1, 1000));
  sub->add_option("--threads", a->threads, "threads for Ceres")->check(CLI::Range(1, 256));
  sub->add_option(
         "--tolerance-q", a->tolerance_q_m,
         "an effect is named only if it changes the stroke prediction by more than this rms [m] "
         "(or the current by --tolerance-i)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  sub->add_option("--tolerance-i", a->tolerance_i_A, "the same for the current [A]")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  sub->add_option("--min-contribution", a->min_contribution_sigma,
                  "and by more than this many noise sigmas rms")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  sub->add_option("--max-rel-se", a->max_rel_se,
                  "never named with a relative standard error above this")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  sub->add_option("--vote-share", a->vote_share,
                  "share of a channel's excess chi2 a candidate must remove to count as explaining "
                  "it (channel vote)")
      ->check(CLI::Range(0.01, 1.0));
  sub->add_flag("--no-channel-vote", a->no_channel_vote,
                "rank by the joint score only (no per-channel vote)");
  sub->add_flag("--no-current", a->no_current,
                "fit and test the stroke only (untrusted current monitor)");
  sub->add_flag("--quiet,-q", a->quiet, "no progress lines");
  sub->add_flag("--no-plot", a->no_plot, "do not draw the figures");
  sub->callback([a] { run_diagnose(*a); });
}

}  // namespace hasel::cli
