// hasel tune: searches the controller gains on the model to minimise a tracking cost over a
// set of scenarios (the voltage limit is in every run; a linearised stability margin over the
// stroke range and the +-20 % mass, +-10 % stiffness box must stay positive), prints the
// before/after metrics and loop margins and writes the tuned controller file. --robust: the
// cost is the worst over a robustness set of plants (mass, stiffness, extra sensor delay,
// laser noise), and the targets (plateau e_r, sine amplitude) are checked on every plant.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "commands.hpp"
#include "hasel/control/tune.hpp"
#include "hasel/deploy/data_dir.hpp"
#include "hasel/service/option_checks.hpp"

namespace hasel::cli {
namespace {

struct TuneArgs {
  std::string controller = deploy::deploy_path("controllers/ida_pbc_ia.json");
  std::vector<std::string> scenarios;
  std::string out = "results/tuned_controller.json";
  int evaluations = 30;
  double min_margin = 0.0;
  bool robust = false;
  double mass_range = 0.2, stiffness_range = 0.2, max_delay_s = 2e-3, noise_m = 5e-6;
  double max_er = 0.01, amp_tolerance = 0.15;
  int threads = 2;
};

void print_margins(const control::ControllerFile& f, const model::ModelParams& p) {
  const auto m = control::loop_margins(f.controller, p, 0.5e-3, 5e-3);
  std::printf(
      "  loop margins (worst over 0.5-5 mm, mass x0.8-1.2, stiffness x0.9-1.1): gain %.1f dB,"
      "  phase %.1f deg at %.1f Hz,  delay %.2f ms%s\n",
      m.gain_margin_dB, m.phase_margin_deg, m.crossover_Hz, m.delay_margin_s * 1e3,
      m.stable ? "" : "  (the linearised loop is UNSTABLE at some point)");
}

/// The targets on every run: plateau e_r <= max_er (runs without a load step), sine amplitude
/// ratio within 1 +- tol.
/// Prints the runs that miss; returns how many.
int check_targets(const control::TuneScore& s, double max_er, double tol) {
  int missed = 0;
  for (const auto& c : s.cases) {
    std::string why;
    if (!c.metrics.finite) why = "non-finite";
    // e_r on the tracking scenarios; a load step's plateau is judged by its recovery instead.
    if (c.metrics.loads.empty() && !c.metrics.plateaus.empty() && c.metrics.max_er_plateau > max_er)
      why += " e_r " + std::to_string(c.metrics.max_er_plateau * 100) + " %";
    for (const auto& sn : c.metrics.sines)
      if (std::fabs(sn.amplitude_ratio - 1) > tol)
        why += " amplitude " + std::to_string(sn.amplitude_ratio);
    if (!why.empty()) {
      ++missed;
      std::printf("    misses: %s [%s]:%s\n", c.name.c_str(), c.variant.c_str(), why.c_str());
    }
  }
  return missed;
}

void print_score(const char* title, const control::TuneScore& s, const control::ControllerFile& f) {
  const auto& g = f.controller.gains;
  std::printf("%s: cost %.4f  stability margin %.3f%s\n", title, s.cost, s.stability_margin,
              s.feasible ? "" : "  (INFEASIBLE)");
  std::printf(
      "  gains: kp %.4g N/m  a1 %.4g A/N  a2 %.4g C/m  kQ %.4g 1/F  Ki %.4g ohm/F"
      "  (Kp = a1 r kp %.3g V/m, Kd = a2 r %.3g V s/m)\n",
      g.kp_N_per_m, g.alpha1_A_per_N, g.alpha2_C_per_m, g.kQ_per_F, g.Ki_ohm_per_F,
      g.alpha1_A_per_N * 8000 * g.kp_N_per_m, g.alpha2_C_per_m * 8000);
  std::printf("  %-22s %-24s %8s %10s %10s %10s %9s %9s %10s\n", "scenario", "plant", "cost",
              "max|e| mm", "RMS e mm", "max e_r %", "amp", "lag deg", "recov [s]");
  for (const auto& c : s.cases) {
    double amp = NAN, lag = NAN, rec = NAN;
    if (!c.metrics.sines.empty()) {
      amp = c.metrics.sines.back().amplitude_ratio;
      lag = c.metrics.sines.back().phase_lag_deg;
    }
    for (const auto& l : c.metrics.loads)
      rec = std::isnan(rec) ? l.recovery_s : std::max(rec, l.recovery_s);
    std::printf("  %-22s %-24s %8.4f %10.4f %10.4f %10.3f %9.3f %9.1f %10.3f\n", c.name.c_str(),
                c.variant.c_str(), c.cost, c.metrics.max_abs_error_m * 1e3,
                c.metrics.rms_error_m * 1e3, c.metrics.max_er_plateau * 100, amp, lag, rec);
  }
}

void run_tune(const TuneArgs& a) {
  std::vector<std::string> scen = a.scenarios;
  if (scen.empty()) {
    const std::string d = deploy::deploy_path("scenarios") + "/";
    scen = {d + "fig8_ramps.json", d + (a.robust ? "fig10_sine_7hz.json" : "fig10_sine_5hz.json"),
            d + "fig11_disturbance.json"};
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
  opt.threads = a.threads;
  if (a.robust) {
    opt.variants =
        control::robustness_set(a.mass_range, a.stiffness_range, a.max_delay_s, a.noise_m);
    std::printf("robustness set: %zu plants x %zu scenarios (worst plant per scenario)\n",
                opt.variants.size(), cases.size());
  }
  opt.progress = [](int n, double cost, const control::ControllerFile&) {
    std::printf("  eval %3d: cost %.4f\n", n, cost);
    std::fflush(stdout);
  };
  control::TuneScore before, after;
  auto tuned = control::tune(start, cases, opt, &before, &after);
  const auto& params = cases.front().config.controller_model;
  print_score("before", before, start);
  print_margins(start, params);
  print_score("after", after, tuned);
  print_margins(tuned, params);
  if (a.robust) {
    std::printf(
        "targets on every plant (plateau e_r <= %.2f %%, sine amplitude within +-%.0f %%):\n",
        a.max_er * 100, a.amp_tolerance * 100);
    const int missed = check_targets(after, a.max_er, a.amp_tolerance);
    std::printf("  %s: %d of %zu runs miss\n", missed ? "NOT MET" : "MET", missed,
                after.cases.size());
  }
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
  sub->add_flag("--robust", a->robust,
                "cost = worst over the robustness set (nominal, mass/stiffness corners, extra "
                "sensor delay, laser noise); check the targets on every plant");
  sub->add_option("--mass-range", a->mass_range, "robust: plant mass x (1 +- this)")
      ->check(checks::range(0, 0.9));
  sub->add_option("--stiffness-range", a->stiffness_range, "robust: spring stiffness x (1 +- this)")
      ->check(checks::range(0, 0.9));
  sub->add_option("--max-delay", a->max_delay_s, "robust: largest extra sensor delay [s]")
      ->check(checks::range(0, 0.05));
  sub->add_option("--noise", a->noise_m, "robust: laser noise sigma of every plant [m]")
      ->check(checks::kNonNegative);
  sub->add_option("--max-er", a->max_er, "robust target: plateau e_r at most (fraction)")
      ->check(checks::kPositive);
  sub->add_option("--amp-tolerance", a->amp_tolerance,
                  "robust target: sine amplitude ratio within 1 +- this")
      ->check(checks::kPositive);
  sub->add_option("--threads", a->threads, "closed-loop runs at a time")->check(CLI::Range(1, 64));
  sub->callback([a] { run_tune(*a); });
}

}  // namespace hasel::cli
