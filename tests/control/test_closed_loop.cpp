// Acceptance: the paper's closed-loop experiments (Section V, Figs. 8-11) on the default rig
// with 1 um laser noise, run in process through the scenario and controller files in deploy/.
#include <gtest/gtest.h>

#include <cmath>

#include "hasel/model/model_file.hpp"
#include "test_support.hpp"

using namespace hasel;
using namespace hasel::control;
using test::scenario_with;

namespace {
void print(const char* what, const Metrics& m) {
  std::printf("[%s] max|e| %.4f mm, RMS %.4f mm, max e_r(plateaus) %.3f %%, V %.0f..%.0f\n", what,
              m.max_abs_error_m * 1e3, m.rms_error_m * 1e3, m.max_er_plateau * 100, m.v_min_V,
              m.v_max_V);
  for (const auto& s : m.sines)
    std::printf("   sine %.1f Hz: amplitude ratio %.3f, lag %.1f deg\n", s.frequency_Hz,
                s.amplitude_ratio, s.phase_lag_deg);
  for (const auto& l : m.loads)
    std::printf("   load -> %.3f kg at %.2f s: recovery %.3f s, ss error %.4f mm\n", l.mass_kg,
                l.t_s, l.recovery_s, l.ss_error_m * 1e3);
}
}  // namespace

TEST(Fig8Ramps, RelativeErrorOnPlateausBelowOnePercentForBothLaws) {
  for (const char* ctl : {"ida_pbc.json", "ida_pbc_ia.json"}) {
    const auto r = run_closed_loop(scenario_with("fig8_ramps.json", ctl));
    print(ctl, r.metrics);
    ASSERT_FALSE(r.failed) << r.error;
    ASSERT_EQ(r.metrics.plateaus.size(), 5u);
    EXPECT_LE(r.metrics.max_er_plateau, 0.01) << ctl;
    EXPECT_LE(r.metrics.v_max_V, 10000.0);
    EXPECT_GE(r.metrics.v_min_V, 0.0);
  }
}

TEST(Fig9Sine, MaxErrorBelow50um) {
  const auto r = run_closed_loop(scenario_with("fig9_sine.json", "ida_pbc_ia.json"));
  print("fig9", r.metrics);
  ASSERT_FALSE(r.failed) << r.error;
  ASSERT_EQ(r.metrics.sines.size(), 1u);
  EXPECT_LE(r.metrics.max_abs_error_m, 0.05e-3);
}

TEST(Fig10Sines, FeedforwardKeepsAmplitudeAndPhaseAt7Hz) {
  // Report both variants per frequency; assert on the best one at 7 Hz.
  double best_amp_err = 1e9, best_lag = 1e9, paper_lag7 = 0;
  for (int f : {1, 3, 5, 7}) {
    for (const char* ctl : {"ida_pbc_ia.json", "ida_pbc_ia_ff.json"}) {
      const auto r =
          run_closed_loop(scenario_with("fig10_sine_" + std::to_string(f) + "hz.json", ctl));
      ASSERT_FALSE(r.failed) << r.error;
      ASSERT_EQ(r.metrics.sines.size(), 1u);
      const auto& s = r.metrics.sines[0];
      std::printf("[fig10 %d Hz %-20s] amplitude ratio %.3f, phase lag %.1f deg, max e %.4f mm\n",
                  f, ctl, s.amplitude_ratio, s.phase_lag_deg, s.max_error_m * 1e3);
      if (f == 7) {
        if (std::fabs(1 - s.amplitude_ratio) < best_amp_err) {
          best_amp_err = std::fabs(1 - s.amplitude_ratio);
          best_lag = s.phase_lag_deg;
        }
        if (std::string(ctl) == "ida_pbc_ia.json") paper_lag7 = s.phase_lag_deg;
      }
    }
  }
  EXPECT_LE(best_amp_err, 0.15);
  EXPECT_LT(best_lag, 30.0);
  EXPECT_GT(best_lag, -30.0);
  // The feedforward must be what buys it: the paper's law lags more at 7 Hz.
  EXPECT_GT(paper_lag7, best_lag);
}

TEST(Fig11Disturbance, IdaPbcKeepsAnErrorAndIntegralActionRemovesIt) {
  const auto a = run_closed_loop(scenario_with("fig11_disturbance.json", "ida_pbc.json"));
  const auto b = run_closed_loop(scenario_with("fig11_disturbance.json", "ida_pbc_ia.json"));
  print("fig11 ida_pbc", a.metrics);
  print("fig11 ida_pbc_ia", b.metrics);
  ASSERT_FALSE(a.failed || b.failed);
  ASSERT_EQ(a.metrics.loads.size(), 2u);
  ASSERT_EQ(b.metrics.loads.size(), 2u);
  // IDA-PBC alone: the 100 g it does not know about leaves a steady error beyond the 2 % band.
  const auto& add = a.metrics.loads[0];
  EXPECT_GT(std::fabs(add.ss_error_m), 0.02 * add.q_ref_m);
  EXPECT_LT(add.recovery_s, 0.0) << "IDA-PBC alone should not return to the band";
  // IDA-PBC + IA: back within 2 % of q* within 1.5 s after each change.
  for (const auto& l : b.metrics.loads) {
    EXPECT_GE(l.recovery_s, 0.0);
    EXPECT_LE(l.recovery_s, 1.5);
    EXPECT_LT(std::fabs(l.ss_error_m), 0.02 * l.q_ref_m);
  }
}

TEST(Fig11Disturbance, AsPrintedIntegralSignDoesNotRejectTheLoad) {
  auto cfg = scenario_with("fig11_disturbance.json", "ida_pbc_ia.json");
  cfg.controller.integral_form = IntegralForm::kAsPrinted;
  cfg.duration_s = 4.0;  // the first load change is enough to show it
  const auto r = run_closed_loop(cfg);
  ASSERT_FALSE(r.metrics.loads.empty());
  const auto& l = r.metrics.loads[0];
  std::printf("as printed: recovery %.3f s, ss error %.4f mm, failed=%d\n", l.recovery_s,
              l.ss_error_m * 1e3, r.failed);
  EXPECT_TRUE(r.failed || l.recovery_s < 0 || std::fabs(l.ss_error_m) > 0.02 * l.q_ref_m);
}

// The controller's model differs from the plant: load mass x 0.8 / 1.2, spring stiffness
// x 0.9 / 1.1. IDA-PBC + IA must still converge on every scenario.
class Robustness : public ::testing::TestWithParam<std::tuple<double, double>> {};

TEST_P(Robustness, IntegralActionConvergesOnEveryScenario) {
  const auto [ms, ks] = GetParam();
  for (const char* sc :
       {"fig8_ramps.json", "fig9_sine.json", "fig10_sine_7hz.json", "fig11_disturbance.json"}) {
    const bool ff = std::string(sc).find("fig10") != std::string::npos;
    auto cfg = scenario_with(sc, ff ? "ida_pbc_ia_ff.json" : "ida_pbc_ia.json");
    cfg.plant.mass_scale = ms;
    cfg.plant.stiffness_scale = ks;
    const auto r = run_closed_loop(cfg);
    ASSERT_FALSE(r.failed) << sc << ": " << r.error;
    std::printf("[mass x%.1f, stiffness x%.1f] %s: max|e| %.4f mm, RMS %.4f mm\n", ms, ks, sc,
                r.metrics.max_abs_error_m * 1e3, r.metrics.rms_error_m * 1e3);
    // Converged: at the end of every plateau the error is inside the 2 % band...
    for (const auto& p : r.metrics.plateaus) {
      double worst = 0;
      for (const auto& row : r.rows)
        if (row.t_s > p.t1_s - 0.2 && row.t_s < p.t1_s)
          worst = std::max(worst, std::fabs(row.q_m - row.q_ref_m));
      EXPECT_LT(worst, 0.02 * p.q_ref_m) << sc << " plateau at " << p.t0_s;
    }
    // ... the load changes are recovered ...
    for (const auto& l : r.metrics.loads) {
      EXPECT_GE(l.recovery_s, 0.0) << sc;
      EXPECT_LE(l.recovery_s, 1.5) << sc;
    }
    // ... and sines are tracked without drift (the last period as good as the first fit).
    for (const auto& s : r.metrics.sines) {
      EXPECT_NEAR(s.amplitude_ratio, 1.0, 0.15) << sc;
      EXPECT_LT(std::fabs(s.phase_lag_deg), 30.0) << sc;
    }
  }
}

INSTANTIATE_TEST_SUITE_P(MassAndStiffness, Robustness,
                         ::testing::Combine(::testing::Values(0.8, 1.2),
                                            ::testing::Values(0.9, 1.1)));

TEST(Amplifier, CurrentLimitSlewsTheOutput) {
  AmplifierModel amp(AmplifierConfig{});
  const double C = 0.5e-9;
  const auto seg = amp.drive(0.0, 1e-3, 5000.0, C);
  // 2 mA into 0.5 nF: 4 V/us, so 5 kV takes 1.25 ms > 1 ms: still ramping at the period's end.
  EXPECT_NEAR(seg(1e-3), 4000.0, 1e-6);
  EXPECT_NEAR(seg(0.5e-3), 2000.0, 1e-6);
  const auto seg2 = amp.drive(1e-3, 1e-3, 5000.0, C);
  EXPECT_NEAR(seg2(1.25e-3), 5000.0, 1e-6);
  EXPECT_NEAR(seg2(2e-3), 5000.0, 1e-6);
  EXPECT_NEAR(amp.drive(2e-3, 1e-3, 1e9, C)(3e-3), 9000.0, 1e-6);  // clamped range then slew
}

TEST(ClosedLoop, PeakCurrentRespectsTheAmplifierLimitAndTheCsvHasTheColumns) {
  auto cfg = scenario_with("fig8_ramps.json", "ida_pbc_ia.json");
  cfg.duration_s = 2.0;
  const auto r = run_closed_loop(cfg);
  ASSERT_FALSE(r.failed);
  double i_max = 0, i_inst_max = 0;
  for (const auto& row : r.rows) {
    i_max = std::max(i_max, std::fabs(row.i_A));
    i_inst_max = std::max(i_inst_max, std::fabs(row.i_inst_A));
  }
  // i_A is the period's mean current, i_inst_A the current at the period boundary; the slew is
  // I_max/C of the plant, so both stay within the limit (plus the small motional current).
  EXPECT_LT(i_max, 2.2e-3);
  EXPECT_LT(i_inst_max, 2.2e-3);
  const auto e = to_experiment(r, cfg);
  for (const char* c : {"t_s", "v_V", "q_m", "i_A", "i_inst_A", "q_ref_m", "v_cmd_V", "q_est_m"})
    EXPECT_TRUE(e.has(c)) << c;
  EXPECT_EQ(e.columns[0], "t_s");
  EXPECT_EQ(e.rows(), r.rows.size());
}

TEST(ClosedLoop, NodeSurvivesNonFiniteSensorSamples) {
  const auto p = model::default_rig_params();
  ControllerConfig cc;
  cc.integral_action = true;
  cc.gains.Ki_ohm_per_F = 3.2e8;
  Trajectory tr(0);
  tr.ramp(2e-3, 0.5).hold(1.0);
  ControllerNode node(p, cc, EstimatorConfig{}, tr);
  node.reset(0, 0);
  for (int k = 0; k < 200; ++k) {
    SensorSample s;
    s.t_s = k * 1e-3;
    s.q_m = (k % 7 == 3) ? std::nan("") : 1e-3;
    s.v_monitor_V = (k % 11 == 5) ? INFINITY : 3000;
    const auto c = node.step(s);
    ASSERT_TRUE(std::isfinite(c.v_cmd_V));
    ASSERT_GE(c.v_cmd_V, 0.0);
    ASSERT_LE(c.v_cmd_V, 10000.0);
  }
}

// A run whose rows would not fit in memory is refused with the figure, before any allocation
// (it was a bare std::bad_alloc).
TEST(ClosedLoop, RefusesARunTooLongToHoldWithTheFigure) {
  auto cfg = scenario_with("fig8_ramps.json", "ida_pbc_ia.json");
  cfg.duration_s = 1e9;
  try {
    run_closed_loop(cfg);
    FAIL() << "accepted";
  } catch (const std::length_error& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("1e+12 rows"), std::string::npos) << m;
    EXPECT_NE(m.find("GB limit"), std::string::npos) << m;
  }
}
