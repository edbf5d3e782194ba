// hasel simulate: model file + load mass + input -> experiment CSV (+ .meta.json).
#include <cmath>
#include <fstream>
#include <iostream>
#include <sstream>
#include <stdexcept>

#include "commands.hpp"
#include "hasel/io/experiment_csv.hpp"
#include "hasel/model/effects.hpp"
#include "hasel/model/model_file.hpp"
#include "hasel/sim/open_loop.hpp"
#include "hasel/sim/simulator.hpp"

namespace hasel::cli {
namespace {

struct SimulateArgs {
  std::string model_path;
  double mass_kg = 0.2;
  std::string input_csv;
  std::string kind = "step";
  double volts = 5000;
  double offset_V = 3000;
  double amplitude_V = 2000;
  double frequency_Hz = 1.0;
  double t_on_s = 0.1;
  double ramp_s = 1.0;
  double duration_s = 2.0;
  double rate_Hz = 1000;
  std::string out = "simulation.csv";
  double rtol = 1e-8;
};

sim::PiecewiseLinear input_from_csv(const std::string& path) {
  // Any CSV with columns t_s and v_V (an experiment CSV qualifies); errors name file and line.
  const io::Experiment e = io::read_csv(path, {"t_s", "v_V"});
  const auto& t = e.column("t_s");
  const auto& v = e.column("v_V");
  for (std::size_t k = 0; k < t.size(); ++k)
    if (!std::isfinite(t[k]) || !std::isfinite(v[k]))
      throw std::runtime_error(path + ": row " + std::to_string(k + 2) +
                               ": t_s or v_V is not a finite number");
  if (t.size() < 2) throw std::runtime_error(path + ": input needs at least two samples");
  try {
    return sim::PiecewiseLinear(t, v);
  } catch (const std::invalid_argument& ex) {
    throw std::runtime_error(path + ": " + ex.what());
  }
}

void run_simulate(const SimulateArgs& a) {
  model::ModelFile mf;
  if (a.model_path.empty()) {
    mf.params = model::default_rig_params();
    mf.source = "(built-in default rig)";
  } else {
    mf = model::load_model_file(a.model_path);
  }
  sim::PiecewiseLinear input;
  double duration = a.duration_s;
  std::string description;
  if (!a.input_csv.empty()) {
    input = input_from_csv(a.input_csv);
    if (duration <= 0) duration = input.end_time();
    description = "voltage from " + a.input_csv;
  } else if (a.kind == "step") {
    input = sim::step_input(a.volts, a.t_on_s, duration);
    description = "step to " + std::to_string(a.volts) + " V at t=" + std::to_string(a.t_on_s);
  } else if (a.kind == "sine") {
    input = sim::sine_input(a.offset_V, a.amplitude_V, a.frequency_Hz, duration);
    description = "sine " + std::to_string(a.frequency_Hz) + " Hz";
  } else if (a.kind == "ramp") {
    input = sim::ramp_input(0.0, a.volts, a.t_on_s, a.ramp_s, duration);
    description = "ramp to " + std::to_string(a.volts) + " V";
  } else {
    throw std::runtime_error("--input must be step, sine or ramp (or give --input-csv)");
  }
  sim::SimOptions opt;
  opt.rtol = a.rtol;
  sim::EnergyAccount energy;
  // The model file's effects (an augmented model from hasel diagnose) run in the simulator.
  const model::EffectParams effects = model::parse_effects(mf.effects, mf.source);
  const auto pts =
      sim::simulate(mf.params, effects, a.mass_kg, input, duration, a.rate_Hz, {}, opt, &energy);
  io::Experiment e = sim::to_experiment(pts);
  nlohmann::json names = nlohmann::json::array();
  for (const auto& j : mf.effects) names.push_back(j.at("type"));
  e.meta = {{"load_mass_kg", a.mass_kg},
            {"model_file", mf.source},
            {"description", description},
            {"effects", names},
            {"generator", "hasel simulate"}};
  io::write_experiment(e, a.out);
  std::cout << "wrote " << a.out << " (" << pts.size() << " samples, " << duration << " s";
  if (!names.empty()) std::cout << ", effects " << names.dump();
  std::cout << ")\n";
}

}  // namespace

void register_simulate(CLI::App& app) {
  auto args = std::make_shared<SimulateArgs>();
  auto* sub = app.add_subcommand("simulate", "simulate the model open loop -> experiment CSV");
  sub->add_option("--model,-m", args->model_path, "model file (default: built-in default rig)")
      ->check(CLI::ExistingFile);
  sub->add_option("--mass", args->mass_kg, "load mass [kg]")->check(CLI::PositiveNumber);
  sub->add_option("--input-csv", args->input_csv,
                  "voltage input CSV (columns t_s,v_V; others ignored)")
      ->check(CLI::ExistingFile);
  sub->add_option("--input", args->kind, "built-in input: step | sine | ramp");
  sub->add_option("--volts", args->volts, "step/ramp level [V]");
  sub->add_option("--offset", args->offset_V, "sine offset [V]");
  sub->add_option("--amplitude", args->amplitude_V, "sine amplitude [V]");
  sub->add_option("--frequency", args->frequency_Hz, "sine frequency [Hz]");
  sub->add_option("--t-on", args->t_on_s, "step/ramp start time [s]");
  sub->add_option("--ramp-time", args->ramp_s, "ramp duration [s]");
  sub->add_option("--duration", args->duration_s, "simulated time [s] (<=0: input's length)");
  sub->add_option("--rate", args->rate_Hz, "output sample rate [Hz]")->check(CLI::PositiveNumber);
  sub->add_option("--rtol", args->rtol, "CVODE relative tolerance");
  sub->add_option("--out,-o", args->out, "output CSV path");
  sub->callback([args] { run_simulate(*args); });
}

}  // namespace hasel::cli
