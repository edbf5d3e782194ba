// hasel metrics <experiment.csv> [--scenario S]: the tracking metrics table (control::
// compute_metrics, the same as `hasel experiment` prints) of an experiment CSV that has a
// q_ref_m column, e.g. one exported from a rig recording (`hasel export`, `hasel rig`).
//
// Columns used: t_s (+ the sidecar's t0_sample_time_ns when it is a simulation time), the
// stroke q_true_m (SimTruth) if present and finite, else the measured q_m; q_ref_m; the
// voltage v_cmd_V if present, else v_V. The reference segments (plateaus, sines), the metrics
// settings and the load changes come from the scenario file: --scenario, else the sidecar's
// "scenario" key (written by `hasel rig`), else the segments are rebuilt from q_ref_m as
// holds and ramps (plateaus only; sines are not recognised then).
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "commands.hpp"
#include "hasel/control/config_files.hpp"
#include "hasel/control/metrics.hpp"
#include "hasel/io/experiment_csv.hpp"
#include "metric_tables.hpp"
#include "plot_figures.hpp"

namespace hasel::cli {

void print_metric_tables(const control::Metrics& m) {
  if (!m.plateaus.empty()) {
    std::printf("   %-10s %8s %8s %10s %10s %11s %10s\n", "plateau", "t0 [s]", "q* [mm]",
                "max e_r %", "mean e_r %", "settle [s]", "overshoot");
    for (const auto& p : m.plateaus)
      std::printf("   %-10s %8.2f %8.3f %10.3f %10.3f %11.3f %9.1f%%\n",
                  p.label.empty() ? "-" : p.label.c_str(), p.t0_s, p.q_ref_m * 1e3, p.max_er * 100,
                  p.mean_er * 100, p.settling_s, p.overshoot * 100);
  }
  if (!m.sines.empty()) {
    std::printf("   %-10s %8s %10s %12s %12s\n", "sine", "f [Hz]", "amp ratio", "lag [deg]",
                "max e [mm]");
    for (const auto& s : m.sines)
      std::printf("   %-10s %8.2f %10.3f %12.1f %12.4f\n", s.label.empty() ? "-" : s.label.c_str(),
                  s.frequency_Hz, s.amplitude_ratio, s.phase_lag_deg, s.max_error_m * 1e3);
  }
  if (!m.loads.empty()) {
    std::printf("   %-10s %8s %8s %12s %13s %14s\n", "load", "t [s]", "q* [mm]", "peak |e| mm",
                "recovery [s]", "ss error [mm]");
    for (const auto& l : m.loads)
      std::printf("   %-10.3f %8.2f %8.3f %12.4f %13.3f %14.4f\n", l.mass_kg, l.t_s,
                  l.q_ref_m * 1e3, l.peak_deviation_m * 1e3, l.recovery_s, l.ss_error_m * 1e3);
  }
}

namespace {

void print_table(const control::Metrics& m) {
  std::printf("   max |e| %.4f mm   RMS e %.4f mm   max e_r on plateaus %.3f %%\n",
              m.max_abs_error_m * 1e3, m.rms_error_m * 1e3, m.max_er_plateau * 100);
  std::printf("   voltage %.0f .. %.0f V\n", m.v_min_V, m.v_max_V);
  print_metric_tables(m);
  if (!m.finite) std::printf("   (non-finite values in the trace)\n");
}

}  // namespace

control::Metrics print_csv_metrics(const std::string& csv_path, const std::string& scenario_arg) {
  const io::Experiment e = io::read_experiment(csv_path);
  const CsvMetrics r = csv_metrics(e, scenario_arg);
  if (!r.note.empty()) std::printf("   (%s)\n", r.note.c_str());
  std::printf("\n== metrics of %s (%zu rows, %.3f s; q from %s, v from %s; segments from %s)\n",
              csv_path.c_str(), e.rows(), r.t.empty() ? 0.0 : r.t.back() - r.t.front(),
              r.q_name.c_str(), r.v_name.c_str(),
              r.scenario.empty() ? "q_ref_m" : r.scenario.c_str());
  print_table(r.metrics);
  return r.metrics;
}

void register_metrics(CLI::App& app) {
  struct Args {
    std::string csv, scenario;
  };
  auto a = std::make_shared<Args>();
  auto* sub = app.add_subcommand(
      "metrics", "tracking metrics table of an experiment CSV with q_ref_m (e.g. a rig export)");
  sub->add_option("csv", a->csv, "experiment CSV")->required()->check(CLI::ExistingFile);
  sub->add_option("--scenario,-s", a->scenario,
                  "scenario file for the reference segments and metrics settings (default: the "
                  "sidecar's \"scenario\", else segments rebuilt from q_ref_m)")
      ->check(CLI::ExistingFile);
  sub->callback([a] { (void)print_csv_metrics(a->csv, a->scenario); });
}

}  // namespace hasel::cli
