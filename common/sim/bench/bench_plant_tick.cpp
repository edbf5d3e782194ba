// Benchmark (prints figures; not a test): the cost of one plant tick, as the plant simulator
// service drives its plant (services/plant_simulator: per 1 ms period a new amplifier drive,
// advance to the period's end, sample, the delivered charge), for the plant's integrators.
//
// The command sequences are those of the closed loops of deploy/scenarios fig8_ramps.json and
// fig10_sine_7hz.json (IDA-PBC + IA, control::run_closed_loop with the reference plant); each
// is replayed into a fresh simulator per integrator, timed in thread CPU time (the machine's
// other load does not count, its cache pressure does). The baseline is today's CVODE plant
// (the service's options: BDF order <= 3, at the scenario's rtol 1e-6 and at the 1e-4 of
// deploy/services), measured in the same invocation; then Rodas4 with the simulator's default
// tolerances and with the plant service's (sim::plant_tick_options). Every replay also reports
// its largest stroke and current deviation from a CVODE rtol 1e-8 replay of the same commands
// and the energy balance (15)'s residual over the run as a fraction of int |V i| dt.
//
//   build/common/sim/bench_plant_tick [repetitions (default 5)]
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <string>
#include <vector>

#include "hasel/control/closed_loop.hpp"
#include "hasel/control/config_files.hpp"
#include "hasel/sim/simulator.hpp"

using namespace hasel;

namespace {

double thread_cpu_s() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return static_cast<double>(ts.tv_sec) + 1e-9 * static_cast<double>(ts.tv_nsec);
}

struct Trace {
  std::vector<double> q, i;
  long steps = 0;
  double energy_rel = 0;  // eq. (15): |H(end) - H(0) - predicted change| / int |V i| dt
};

// The plant node's per-period work (PlantSimulatorNode::step without sensors and messages).
Trace replay(const control::ClosedLoopConfig& cfg, const std::vector<double>& v_cmd,
             const sim::SimOptions& opt) {
  const double T = cfg.period_s;
  sim::Simulator sim(control::scaled_plant_params(cfg.plant), cfg.plant.effects,
                     cfg.plant.load_mass_kg * cfg.plant.mass_scale, opt);
  sim.reset({std::max(cfg.start_m, 0.0), 0.0, 0.0}, 0.0);
  const double H0 = sim.sample().H_J;
  control::AmplifierModel amp(cfg.amplifier);
  Trace tr;
  tr.q.reserve(v_cmd.size());
  tr.i.reserve(v_cmd.size());
  double Q_prev = 0, q_prev = 0;
  for (std::size_t k = 0; k < v_cmd.size(); ++k) {
    const double tk = static_cast<double>(k) * T;
    if (k > 0) {
      const double C_load = sim.model().capacitance(std::max(q_prev, 0.0));
      sim.set_input(amp.drive(tk - T, T, v_cmd[k - 1], C_load));
    }
    sim.advance_to(tk);
    const sim::SimPoint now = sim.sample();
    const double Qd = sim.delivered_charge();
    tr.q.push_back(now.q_m);
    tr.i.push_back(k > 0 ? (Qd - Q_prev) / T : 0.0);
    Q_prev = Qd;
    q_prev = now.q_m;
  }
  tr.steps = sim.steps_taken();
  const auto& e = sim.energy();
  tr.energy_rel = std::abs(sim.sample().H_J - H0 - e.predicted_change_J()) / e.abs_input_J;
  return tr;
}

double max_dev(const std::vector<double>& a, const std::vector<double>& b) {
  double m = 0;
  for (std::size_t k = 0; k < a.size(); ++k) m = std::max(m, std::abs(a[k] - b[k]));
  return m;
}

sim::SimOptions cvode_plant(double rtol) {  // services/plant_simulator's CVODE options
  sim::SimOptions o = sim::plant_tick_options(sim::Integrator::kCvode);
  o.rtol = rtol;
  return o;
}

}  // namespace

int main(int argc, char** argv) {
  const int reps = argc > 1 ? std::max(1, std::atoi(argv[1])) : 5;
  const std::string d = std::string(HASEL_SOURCE_DIR) + "/deploy/";
  std::printf("bench_plant_tick: us of thread CPU per actuator-tick (median of %d), 1 kHz\n", reps);
  for (const char* scen : {"fig8_ramps.json", "fig10_sine_7hz.json"}) {
    const auto sf = control::load_scenario_file(d + "scenarios/" + scen);
    const auto cfg = control::with_controller(
        sf.config, control::load_controller_file(d + "controllers/ida_pbc_ia.json"));
    const auto loop = control::run_closed_loop(cfg);
    if (loop.failed) {
      std::printf("%s: closed loop failed: %s\n", scen, loop.error.c_str());
      return 1;
    }
    std::vector<double> v_cmd;
    for (const auto& r : loop.rows) v_cmd.push_back(r.v_cmd_V);
    const Trace ref = replay(cfg, v_cmd, cvode_plant(1e-8));
    std::printf("%s (%zu ticks; deviations from a CVODE rtol 1e-8 replay of the same commands)\n",
                scen, v_cmd.size());
    struct Variant {
      const char* name;
      sim::SimOptions opt;
    };
    sim::SimOptions strict;  // the simulator's defaults (ideal voltage jumps)
    strict.integrator = sim::Integrator::kRodas4;
    const std::vector<Variant> variants = {
        {"cvode rtol 1e-6 (baseline)", cvode_plant(1e-6)},
        {"cvode rtol 1e-4", cvode_plant(1e-4)},
        {"rodas4 SimOptions defaults", strict},
        {"rodas4 plant tick (service)", sim::plant_tick_options()}};
    double base_us = 0;
    for (const auto& v : variants) {
      std::vector<double> us;
      Trace tr;
      for (int r = 0; r < reps; ++r) {
        const double t0 = thread_cpu_s();
        tr = replay(cfg, v_cmd, v.opt);
        us.push_back((thread_cpu_s() - t0) * 1e6 / static_cast<double>(v_cmd.size()));
      }
      std::sort(us.begin(), us.end());
      const double med = us[us.size() / 2];
      if (base_us == 0) base_us = med;
      std::printf(
          "  %-28s %8.2f us/tick (best %7.2f)  %6.1f steps/tick  x%6.1f vs baseline"
          "  max|dq| %.3g um  max|di_avg| %.3g uA  (15) %.2g\n",
          v.name, med, us.front(),
          static_cast<double>(tr.steps) / static_cast<double>(v_cmd.size()), base_us / med,
          max_dev(tr.q, ref.q) * 1e6, max_dev(tr.i, ref.i) * 1e6, tr.energy_rel);
    }
  }
  return 0;
}
