// The figures of the `hasel` tool, from experiment CSVs (common/plot renders them):
//   tracking_figure   one closed-loop run, the paper's layouts chosen by what the scenario
//                     holds: Fig. 8 (ramps/plateaus: reference vs stroke, error, voltage),
//                     Fig. 9/10 (sines: the same, each sine's amplitude ratio and phase lag
//                     noted), Fig. 11 (load changes: + the load mass, each change marked and
//                     its recovery noted);
//   bode_figure       amplitude ratio [dB] and phase lag [deg] over frequency, one curve per
//                     controller, from the sines of several runs (Fig. 10 summary);
//   identification    measured vs the initial and the identified model per experiment.
// csv_metrics() is the computation behind `hasel metrics` (the same numbers as the table).
#pragma once

#include <string>
#include <vector>

#include "hasel/control/metrics.hpp"
#include "hasel/io/experiment_csv.hpp"
#include "hasel/model/params.hpp"
#include "hasel/plot/figure.hpp"

namespace hasel::identify {
struct PreparedExperiment;
}

namespace hasel::cli {

struct CsvMetrics {
  control::Metrics metrics;
  std::vector<double> t;       // t_s on the reference's clock (t0_sample_time_ns added)
  std::string q_name, v_name;  // stroke and voltage columns used
  std::string scenario;        // "" when segments came from q_ref_m
  std::vector<std::pair<double, double>> loads;  // (t_s, mass_kg) of the scenario
  std::string note;                              // e.g. the sidecar's scenario was not found
};

// Throws std::runtime_error naming the file if it has no q_ref_m column.
CsvMetrics csv_metrics(const io::Experiment& e, const std::string& scenario_arg);

plot::Figure tracking_figure(const io::Experiment& e, const CsvMetrics& m);

struct SinePoint {
  std::string controller;
  double frequency_Hz = 0, amplitude_ratio = 0, phase_lag_deg = 0;
};
plot::Figure bode_figure(const std::vector<SinePoint>& points);

// <base>.png / .svg of one experiment CSV (tracking_figure); returns the PNG path.
std::string plot_experiment_csv(const std::string& csv, const std::string& base,
                                const std::string& scenario = {});

// One comparison figure per experiment, <prefix><k>_<source>.png/.svg/.csv: measured vs the
// model simulated (quasi-static, as identify fits it) with `initial` and `fitted` parameters.
std::vector<std::string> write_identification_figures(
    const std::vector<identify::PreparedExperiment>& exps, const model::ModelParams& initial,
    const model::ModelParams& fitted, const std::string& prefix);

// A file name part from a source path: its file name with [^A-Za-z0-9_-] as '_'.
std::string safe_file_part(std::string s);

}  // namespace hasel::cli

namespace hasel::cli {
// A measured record without reference (e.g. identification data): stroke, current, voltage.
plot::Figure experiment_figure(const io::Experiment& e);
}  // namespace hasel::cli
