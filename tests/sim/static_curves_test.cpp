// The default rig behaves like the paper's (issue ranges): static stroke, load dependence,
// open-loop natural frequency and damping ratio, measured on simulated step responses.
#include <gtest/gtest.h>

#include <cmath>

#include "hasel/model/model_file.hpp"
#include "hasel/sim/simulator.hpp"

namespace hasel::sim {
namespace {

double steady_stroke(double V, double m) {
  Simulator sim(model::default_rig_params(), m);
  sim.set_voltage(V);
  sim.advance_to(5.0);
  return sim.state().q;
}

TEST(DefaultRig, StaticStrokeIsInThePapersRange) {
  for (double V : {4000.0, 5000.0, 6000.0}) {
    const double q = steady_stroke(V, 0.2);
    EXPECT_GT(q, 1.8e-3) << V;  // "about 2-5 mm for 4-6 kV at 200 g"
    EXPECT_LT(q, 5.0e-3) << V;
  }
  EXPECT_GE(steady_stroke(7900, 0.2), 5e-3);  // the paper's 5 mm plateau is reachable < 8 kV
}

TEST(DefaultRig, LargerLoadsGiveLessStroke) {
  double prev = 1;
  for (double m : {0.1, 0.15, 0.2, 0.25, 0.3}) {
    const double q = steady_stroke(5000, m);
    EXPECT_LT(q, prev) << m;
    prev = q;
  }
}

// Small step around an operating point; frequency and damping from the logarithmic decrement
// of the free oscillation (peaks of q - q_final).
TEST(DefaultRig, NaturalFrequencyAndDampingRatioInRange) {
  for (double V : {4000.0, 5000.0, 6000.0}) {
    Simulator sim(model::default_rig_params(), 0.2);
    sim.set_voltage(V);
    sim.advance_to(5.0);
    sim.set_voltage(V + 100);
    std::vector<double> t, q;
    for (int k = 1; k <= 3000; ++k) {
      sim.advance_to(5.0 + k * 1e-4);
      t.push_back(sim.time());
      q.push_back(sim.state().q);
    }
    sim.advance_to(10.0);
    const double qf = sim.state().q;
    std::vector<double> pt, pv;  // extrema of the deviation
    for (std::size_t k = 1; k + 1 < q.size(); ++k) {
      const double a = q[k - 1] - qf, b = q[k] - qf, c = q[k + 1] - qf;
      if ((b > a && b > c) || (b < a && b < c)) pt.push_back(t[k]), pv.push_back(std::abs(b));
    }
    ASSERT_GE(pt.size(), 3u) << "no oscillation at " << V;
    // Successive extrema are half a period apart; the decrement per half period is
    // exp(-zeta pi / sqrt(1 - zeta^2)).
    const double half = pt[2] - pt[1];
    const double fd = 1.0 / (2 * half);
    const double delta = std::log(pv[1] / pv[2]);
    const double zeta = delta / std::sqrt(M_PI * M_PI + delta * delta);
    const double fn = fd / std::sqrt(1 - zeta * zeta);
    EXPECT_GT(fn, 5.0) << V;
    EXPECT_LT(fn, 15.0) << V;
    EXPECT_GT(zeta, 0.2) << V;
    EXPECT_LT(zeta, 0.6) << V;
    RecordProperty("fn_" + std::to_string(int(V)), std::to_string(fn));
    RecordProperty("zeta_" + std::to_string(int(V)), std::to_string(zeta));
  }
}

}  // namespace
}  // namespace hasel::sim
