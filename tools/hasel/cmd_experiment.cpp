// hasel experiment <scenario.json>: runs a closed-loop scenario in process (simulator + sensor
// model + estimator + IDA-PBC controller + amplifier model), prints a metrics table per
// controller, writes one experiment CSV per controller and draws its figure (`hasel plot`: the
// paper's layout for the scenario, plus the Bode summary when the runs hold sines of several
// frequencies; --no-plot: none).
#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "commands.hpp"
#include "hasel/control/config_files.hpp"
#include "hasel/deploy/data_dir.hpp"
#include "hasel/io/experiment_csv.hpp"
#include "hasel/service/option_checks.hpp"
#include "metric_tables.hpp"

namespace hasel::cli {
namespace {

struct ExperimentArgs {
  std::string scenario;
  std::vector<std::string> controllers;
  std::string out_dir = "results";
  double mass_scale = 0, stiffness_scale = 0;
  double q_noise_m = -1;
  bool no_csv = false;
  bool no_plot = false;
};

std::string controller_path(const std::string& name, const std::string& scenario_path) {
  namespace fs = std::filesystem;
  if (fs::exists(name)) return name;
  for (const fs::path& base : {fs::path(scenario_path).parent_path() / ".." / "controllers",
                               fs::path(deploy::deploy_path("controllers"))}) {
    if (fs::exists(base / name)) return (base / name).string();
  }
  throw std::runtime_error(name +
                           ": controller file not found (looked beside the scenario and "
                           "in deploy/controllers)");
}

void print_metrics(const std::string& ctl, const control::ClosedLoopResult& r) {
  const auto& m = r.metrics;
  std::printf("\n== %s%s\n", ctl.c_str(), r.failed ? "  (SIMULATION FAILED)" : "");
  if (r.failed) std::printf("   error: %s\n", r.error.c_str());
  std::printf("   max |e| %.4f mm   RMS e %.4f mm   max e_r on plateaus %.3f %%\n",
              m.max_abs_error_m * 1e3, m.rms_error_m * 1e3, m.max_er_plateau * 100);
  std::printf("   voltage %.0f .. %.0f V   saturated %.1f %% of periods\n", m.v_min_V, m.v_max_V,
              m.saturated_fraction * 100);
  print_metric_tables(m);
}

void run_experiment(const ExperimentArgs& a) {
  auto sc = control::load_scenario_file(a.scenario);
  auto cfg = sc.config;
  if (a.mass_scale > 0) cfg.plant.mass_scale = a.mass_scale;
  if (a.stiffness_scale > 0) cfg.plant.stiffness_scale = a.stiffness_scale;
  if (a.q_noise_m >= 0) cfg.sensors.q_noise_m = a.q_noise_m;
  std::vector<std::string> ctls = a.controllers.empty() ? sc.controllers : a.controllers;
  if (ctls.empty()) ctls = {"ida_pbc_ia.json"};
  std::printf(
      "scenario %s (%s): %.2f s, plant mass %.3f kg x %.2f, stiffness x %.2f, "
      "laser noise %.2g m, period %.4g s\n",
      cfg.name.c_str(), a.scenario.c_str(),
      cfg.duration_s > 0 ? cfg.duration_s : cfg.reference.duration_s(), cfg.plant.load_mass_kg,
      cfg.plant.mass_scale, cfg.plant.stiffness_scale, cfg.sensors.q_noise_m, cfg.period_s);
  std::vector<std::string> csvs;
  for (const auto& name : ctls) {
    const std::string cpath = controller_path(name, a.scenario);
    const auto cf = control::load_controller_file(cpath);
    const auto run_cfg = control::with_controller(cfg, cf);
    const auto r = control::run_closed_loop(run_cfg);
    print_metrics(cf.controller.name, r);
    if (!a.no_csv) {
      std::filesystem::create_directories(a.out_dir);
      const auto path =
          (std::filesystem::path(a.out_dir) / (cfg.name + "__" + cf.controller.name + ".csv"))
              .string();
      io::Experiment e = control::to_experiment(r, run_cfg);
      e.meta["scenario"] = std::filesystem::absolute(a.scenario).lexically_normal().string();
      e.meta["controller_file"] = std::filesystem::absolute(cpath).lexically_normal().string();
      e.meta["controller"] = cf.controller.name;
      io::write_experiment(e, path);
      std::printf("   wrote %s\n", path.c_str());
      if (!r.failed) csvs.push_back(path);
    }
  }
  if (!a.no_plot && !csvs.empty()) {
    std::printf("\n");
    plot_inputs(csvs);
  }
}

}  // namespace

void register_experiment(CLI::App& app) {
  auto a = std::make_shared<ExperimentArgs>();
  auto* sub = app.add_subcommand("experiment",
                                 "run a closed-loop scenario in process; metrics table + CSV");
  sub->add_option("scenario", a->scenario, "scenario file (deploy/scenarios/*.json)")
      ->required()
      ->check(CLI::ExistingFile);
  sub->add_option("--controller,-c", a->controllers,
                  "controller file(s) (default: the scenario's list)");
  sub->add_option("--out-dir,-o", a->out_dir, "folder for the CSVs");
  sub->add_option("--mass-scale", a->mass_scale, "plant load mass x this (robustness)")
      ->check(checks::kPositive);
  sub->add_option("--stiffness-scale", a->stiffness_scale, "plant spring stiffness x this")
      ->check(checks::kPositive);
  sub->add_option("--q-noise", a->q_noise_m, "laser noise sigma [m]")->check(checks::kNonNegative);
  sub->add_flag("--no-csv", a->no_csv, "do not write CSVs (nor figures)");
  sub->add_flag("--no-plot", a->no_plot, "do not draw the figures");
  sub->callback([a] { run_experiment(*a); });
}

}  // namespace hasel::cli
