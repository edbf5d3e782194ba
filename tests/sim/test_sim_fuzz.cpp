// Robustness of the simulator on fast piecewise-linear inputs: kinks and jumps closer than the
// output step (1 ms ramps, staircases, the tool's own CSV fed back), by a seeded, bounded
// fuzz over random staircase/ramp signals for both integrators. Every case must integrate
// (no SimulatorError) with finite output and a closed energy balance (eq. 15).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdint>
#include <string>
#include <vector>

#include "hasel/io/experiment_csv.hpp"
#include "hasel/model/model_file.hpp"
#include "hasel/sim/open_loop.hpp"
#include "hasel/sim/simulator.hpp"

using namespace hasel;

namespace {

// splitmix64: the same sequence on every platform (std:: distributions are not portable).
class Rng {
 public:
  explicit Rng(uint64_t seed) : s_(seed) {}
  uint64_t next() {
    uint64_t z = (s_ += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  double uniform(double a, double b) { return a + (b - a) * (next() >> 11) * 0x1.0p-53; }
  /// Log-uniform in [a, b] (a > 0): time gaps from microseconds to milliseconds.
  double log_uniform(double a, double b) { return a * std::pow(b / a, uniform(0, 1)); }

 private:
  uint64_t s_;
};

struct Case {
  sim::PiecewiseLinear input;
  double mass_kg;
  std::string what;
};

// A random signal over ~[0, 0.12] s: knots with gaps from 1 us to 30 ms (a long hold, pinned
// at rest or not, then a kink); each knot either a
// jump (a staircase step) or a ramp end, to 0..8 kV (sometimes back to 0 V).
Case random_case(Rng& rng, int index) {
  std::vector<double> t{0.0}, v{0.0};
  const double end = 0.12;
  double tk = rng.uniform(0.0, 0.01);
  int jumps = 0, ramps = 0;
  while (tk < end) {
    const double target = rng.uniform(0, 1) < 0.15 ? 0.0 : rng.uniform(0.0, 8000.0);
    if (rng.uniform(0, 1) < 0.4) {  // jump: two knots at the same time
      t.push_back(tk);
      v.push_back(v.back());
      t.push_back(tk);
      v.push_back(target);
      ++jumps;
    } else {
      t.push_back(tk);
      v.push_back(target);
      ++ramps;
    }
    tk += rng.log_uniform(1e-6, 3e-2);
  }
  Case c{sim::PiecewiseLinear(t, v), rng.uniform(0.05, 0.5), ""};
  c.what = "case " + std::to_string(index) + " (" + std::to_string(jumps) + " jumps, " +
           std::to_string(ramps) + " ramp knots, m = " + std::to_string(c.mass_kg) + " kg)";
  return c;
}

void expect_integrates(const Case& c, const sim::SimOptions& opt) {
  sim::EnergyAccount e;
  std::vector<sim::SimPoint> pts;
  ASSERT_NO_THROW(
      pts = sim::simulate(model::default_rig_params(), c.mass_kg, c.input, 0.12, 1000, {}, opt, &e))
      << c.what << " with " << sim::to_string(opt.integrator);
  ASSERT_EQ(pts.size(), 121u);
  for (const auto& p : pts) {
    ASSERT_TRUE(std::isfinite(p.q_m) && std::isfinite(p.Q_C) && std::isfinite(p.i_A)) << c.what;
    ASSERT_GE(p.q_m, 0.0) << c.what;
  }
  const double dH = pts.back().H_J - pts.front().H_J;
  EXPECT_LT(std::abs(dH - e.predicted_change_J()), 1e-6 * e.abs_input_J + 1e-12)
      << c.what << " with " << sim::to_string(opt.integrator);
}

}  // namespace

TEST(SimulatorFuzz, RandomStaircasesAndRampsIntegrateWithCvode) {
  Rng rng(20261217);
  sim::SimOptions opt;  // rtol 1e-8: the hasel simulate default
  for (int k = 0; k < 24; ++k) expect_integrates(random_case(rng, k), opt);
}

TEST(SimulatorFuzz, RandomStaircasesAndRampsIntegrateWithRodas4) {
  Rng rng(20261217);
  sim::SimOptions opt;
  opt.integrator = sim::Integrator::kRodas4;
  for (int k = 0; k < 24; ++k) expect_integrates(random_case(rng, k), opt);
}

TEST(SimulatorFuzz, OneMillisecondRampTo5kVIntegrates) {
  // hasel simulate --input ramp --volts 5000 --ramp-time 0.001 (its t_on 0.1 s, 2 s).
  const auto input = sim::ramp_input(0.0, 5000.0, 0.1, 0.001, 2.0);
  for (auto integrator : {sim::Integrator::kCvode, sim::Integrator::kRodas4}) {
    sim::SimOptions opt;
    opt.integrator = integrator;
    std::vector<sim::SimPoint> pts;
    ASSERT_NO_THROW(pts =
                        sim::simulate(model::default_rig_params(), 0.2, input, 2.0, 1000, {}, opt))
        << sim::to_string(integrator);
    EXPECT_GT(pts.back().q_m, 1e-3) << "5 kV lifts the default rig by millimetres";
  }
}

TEST(SimulatorFuzz, ItsOwnCsvFedBackAsInputIntegrates) {
  // What hasel simulate writes (the experiment CSV, 10 significant digits) read back as the
  // input of a second run, as --input-csv does: a kink at every 1 ms sample.
  const auto first = sim::simulate(model::default_rig_params(), 0.2,
                                   sim::ramp_input(0.0, 5000.0, 0.1, 0.001, 0.5), 0.5, 1000);
  const std::string path = testing::TempDir() + "sim_fuzz_fed_back.csv";
  io::write_experiment(sim::to_experiment(first), path);
  const io::Experiment e = io::read_csv(path, {"t_s", "v_V"});
  const sim::PiecewiseLinear fed_back(e.column("t_s"), e.column("v_V"));
  std::vector<sim::SimPoint> second;
  ASSERT_NO_THROW(second = sim::simulate(model::default_rig_params(), 0.2, fed_back, 0.5, 1000));
  EXPECT_NEAR(second.back().q_m, first.back().q_m, 1e-6);
}
