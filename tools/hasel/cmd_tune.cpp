// hasel tune: searches the controller gains on the model to minimise a tracking cost over a
// set of scenarios (the voltage limit is in every run; a linearised stability margin over the
// stroke range and the +-20 % mass, +-10 % stiffness box must stay positive), prints the
// before/after metrics and writes the tuned controller file.
#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "commands.hpp"
#include "hasel/control/tune.hpp"
#include "hasel/deploy/data_dir.hpp"
#include "option_checks.hpp"

namespace hasel::cli {
namespace {

struct TuneArgs {
  std::string controller = deploy::deploy_path("controllers/ida_pbc_ia.json");
  std::vector<std::string> scenarios;
  std::string out = "results/tuned_controller.json";
  int evaluations = 30;
  double min_margin = 0.0;
};

void print_score(const char* title, const control::TuneScore& s, const control::ControllerFile& f) {
  const auto& g = f.controller.gains;
  std::printf("%s: cost %.4f  stability margin %.3f%s\n", title, s.cost, s.stability_margin,
              s.feasible ? "" : "  (INFEASIBLE)");
  std::printf(
      "  gains: kp %.4g N/m  a1 %.4g A/N  a2 %.4g C/m  kQ %.4g 1/F  Ki %.4g ohm/F"
      "  (Kp = a1 r kp %.3g V/m, Kd = a2 r %.3g V s/m)\n",
      g.kp_N_per_m, g.alpha1_A_per_N, g.alpha2_C_per_m, g.kQ_per_F, g.Ki_ohm_per_F,
      g.alpha1_A_per_N * 8000 * g.kp_N_per_m, g.alpha2_C_per_m * 8000);
  std::printf("  %-22s %8s %10s %10s %10s %9s %9s %10s\n", "scenario", "cost", "max|e| mm",
              "RMS e mm", "max e_r %", "amp", "lag deg", "recov [s]");
  for (const auto& c : s.cases) {
    double amp = NAN, lag = NAN, rec = NAN;
    if (!c.metrics.sines.empty()) {
      amp = c.metrics.sines.back().amplitude_ratio;
      lag = c.metrics.sines.back().phase_lag_deg;
    }
    for (const auto& l : c.metrics.loads)
      rec = std::isnan(rec) ? l.recovery_s : std::max(rec, l.recovery_s);
    std::printf("  %-22s %8.4f %10.4f %10.4f %10.3f %9.3f %9.1f %10.3f\n", c.name.c_str(), c.cost,
                c.metrics.max_abs_error_m * 1e3, c.metrics.rms_error_m * 1e3,
                c.metrics.max_er_plateau * 100, amp, lag, rec);
  }
}

void run_tune(const TuneArgs& a) {
  std::vector<std::string> scen = a.scenarios;
  if (scen.empty()) {
    const std::string d = deploy::deploy_path("scenarios") + "/";
    scen = {d + "fig8_ramps.json", d + "fig10_sine_5hz.json", d + "fig11_disturbance.json"};
  }
  std::vector<control::TuneCase> cases;
  for (const auto& s : scen) {
    const auto sf = control::load_scenario_file(s);
    cases.push_back({sf.config.name, sf.config, 1.0});
  }
  const auto start = control::load_controller_file(a.controller);
  control::TuneOptions opt;
  opt.max_evaluations = a.evaluations;
  opt.min_margin = a.min_margin;
  opt.progress = [](int n, double cost, const control::ControllerFile&) {
    std::printf("  eval %3d: cost %.4f\n", n, cost);
    std::fflush(stdout);
  };
  control::TuneScore before, after;
  auto tuned = control::tune(start, cases, opt, &before, &after);
  print_score("before", before, start);
  print_score("after", after, tuned);
  tuned.controller.name = start.controller.name + "_tuned";
  tuned.description = "tuned by `hasel tune` from " + a.controller + " (cost " +
                      std::to_string(before.cost) + " -> " + std::to_string(after.cost) + ")";
  control::save_controller_file(tuned, a.out);
  std::printf("wrote %s\n", a.out.c_str());
}

}  // namespace

void register_tune(CLI::App& app) {
  auto a = std::make_shared<TuneArgs>();
  auto* sub = app.add_subcommand("tune", "search controller gains on the model over scenarios");
  sub->add_option("--controller,-c", a->controller, "starting controller file")
      ->check(CLI::ExistingFile);
  sub->add_option("--scenario,-s", a->scenarios,
                  "scenario file(s) (default: fig8, fig10 5 Hz, fig11)");
  sub->add_option("--out,-o", a->out, "tuned controller file to write");
  sub->add_option("--evaluations,-n", a->evaluations, "maximum cost evaluations")
      ->check(CLI::Range(1, 1000000));
  sub->add_option("--min-margin", a->min_margin,
                  "required margin 1 - spectral radius with gains x1.5")
      ->check(checks::range(0, 1));
  sub->callback([a] { run_tune(*a); });
}

}  // namespace hasel::cli
