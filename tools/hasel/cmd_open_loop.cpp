// hasel open-loop-demo: the main job before the distributed rig: a 5 kV step with a 200 g
// load, then a 0.2 Hz sine, on the default rig; prints a summary and writes a CSV.
#include <cstdio>
#include <filesystem>
#include <iostream>

#include "commands.hpp"
#include "hasel/io/experiment_csv.hpp"
#include "hasel/model/model_file.hpp"
#include "hasel/service/option_checks.hpp"
#include "hasel/sim/open_loop.hpp"

namespace hasel::cli {

void register_open_loop_demo(CLI::App& app) {
  struct Args {
    std::string model_path;
    std::string out = "results/open_loop.csv";
    sim::OpenLoopDemo demo;
  };
  auto a = std::make_shared<Args>();
  auto* sub = app.add_subcommand("open-loop-demo",
                                 "5 kV step with 200 g, then a 0.2 Hz sine; summary + CSV");
  sub->add_option("--model,-m", a->model_path, "model file (default: built-in default rig)")
      ->check(CLI::ExistingFile);
  sub->add_option("--mass", a->demo.mass_kg, "load mass [kg]")->check(checks::kPositive);
  sub->add_option("--volts", a->demo.step_V, "step level [V]")->check(checks::range(0, 10000));
  sub->add_option("--out,-o", a->out, "output CSV path");
  sub->callback([a] {
    model::ModelFile mf;
    if (a->model_path.empty()) {
      mf.params = model::default_rig_params();
      mf.source = "(built-in default rig)";
    } else {
      mf = model::load_model_file(a->model_path);
    }
    const auto s = sim::run_open_loop_demo(mf.params, a->demo);
    const auto dir = std::filesystem::path(a->out).parent_path();
    if (!dir.empty()) std::filesystem::create_directories(dir);
    io::Experiment e = sim::to_experiment(s.points);
    e.meta = {{"load_mass_kg", a->demo.mass_kg},
              {"model_file", mf.source},
              {"description", "open-loop demo: step then 0.2 Hz sine"}};
    io::write_experiment(e, a->out);
    std::printf("open-loop demo on %s, load %.3f kg\n", mf.source.c_str(), a->demo.mass_kg);
    std::printf("  step %.0f V: final displacement   %.3f mm\n", a->demo.step_V,
                s.step.final_m * 1e3);
    std::printf("                rise time (10-90%%) %.1f ms\n", s.step.rise_time_s * 1e3);
    std::printf("                overshoot          %.1f %%\n", s.step.overshoot * 100);
    std::printf("  sine %.1f Hz: displacement range  %.3f .. %.3f mm\n", a->demo.sine_frequency_Hz,
                s.sine_min_m * 1e3, s.sine_max_m * 1e3);
    std::printf("  peak current                      %.3f mA\n", s.peak_current_A * 1e3);
    std::printf("  energy balance error (eq. 15)     %.2e of int|V i|dt (%.3e J)\n",
                s.energy_balance_error, s.energy.abs_input_J);
    std::printf("  wrote %s\n", a->out.c_str());
  });
}

}  // namespace hasel::cli
