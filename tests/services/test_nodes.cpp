// The service nodes without DDS: ports in, ports out, time passed in.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <string>

#include "amplifier_output_node.hpp"
#include "controller_node.hpp"
#include "hasel/dds/strings.hpp"
#include "plant_simulator_node.hpp"
#include "reference_generator_node.hpp"
#include "sensor_acquisition_node.hpp"

using namespace hasel;
using namespace hasel::services;

namespace {
constexpr int64_t kT = 1000000;  // 1 ms

msg::VoltageCommand cmd(double v, int64_t t) {
  msg::VoltageCommand c{};
  c.v_cmd_V = v;
  c.sample_time_ns = c.source_time_ns = t;
  return c;
}

msg::AdcFrame frame(double laser_V, int64_t t, double i_V = 0, double v_V = 0) {
  msg::AdcFrame f{};
  f.laser_V = laser_V;
  f.current_monitor_V = i_V;
  f.voltage_monitor_V = v_V;
  f.sample_time_ns = f.source_time_ns = t;
  f.tick = static_cast<uint64_t>(t / kT);
  return f;
}
}  // namespace

TEST(ReferenceGeneratorNode, SamplesTrajectoryAndHoldsAfterEnd) {
  control::Trajectory tr(0.0);
  tr.ramp(1e-3, 1.0);
  ReferenceGeneratorNode n(tr, 4);
  auto r = n.step(0.5, 500, 400);
  EXPECT_NEAR(r.q_ref_m, 0.5e-3, 1e-12);
  EXPECT_NEAR(r.dq_ref_mps, 1e-3, 1e-12);
  EXPECT_EQ(r.actuator_id, 4u);
  EXPECT_EQ(r.sample_time_ns, 500);
  EXPECT_EQ(r.source_time_ns, 400);
  r = n.step(2.0, 0, 0);
  EXPECT_NEAR(r.q_ref_m, 1e-3, 1e-12);
  EXPECT_EQ(r.dq_ref_mps, 0.0);
  EXPECT_EQ(r.seq, 1u);
}

TEST(SensorAcquisitionNode, CalibratesAndFlagsDropoutsAndOutliers) {
  SensorAcquisitionConfig cfg;
  cfg.calibration.laser_m_per_V = 1e-3;
  cfg.calibration.laser_offset_V = 0.1;
  SensorAcquisitionNode n(cfg);
  auto m = n.step(frame(1.1, 0, 1.0, 2.0));
  EXPECT_NEAR(m.q_m, 1e-3, 1e-12);
  EXPECT_NEAR(m.i_A, 2e-4, 1e-15);
  EXPECT_NEAR(m.v_monitor_V, 2000, 1e-9);
  EXPECT_EQ(m.flags & hasel_MEAS_FLAG_OUTLIER, hasel_MEAS_FLAG_OUTLIER);  // 1 mm jump from 0
  for (int k = 1; k < 10; ++k) m = n.step(frame(1.1, k * kT));
  EXPECT_EQ(m.flags, 0u);  // accepted after outlier_accept_after samples
  // Dropout: laser at its rail -> flagged, estimator holds the last good q.
  m = n.step(frame(10.0, 10 * kT));
  EXPECT_TRUE(m.flags & hasel_MEAS_FLAG_DROPOUT);
  EXPECT_NEAR(m.q_est_m, 1e-3, 5e-5);
  m = n.step(frame(std::numeric_limits<double>::quiet_NaN(), 11 * kT));
  EXPECT_TRUE(m.flags & hasel_MEAS_FLAG_DROPOUT);
  EXPECT_TRUE(std::isfinite(m.q_est_m));
  // A single spike is an outlier.
  m = n.step(frame(5.0, 12 * kT));
  EXPECT_TRUE(m.flags & hasel_MEAS_FLAG_OUTLIER);
  m = n.step(frame(1.1, 13 * kT, 9.9995));
  EXPECT_EQ(m.flags, static_cast<uint32_t>(hasel_MEAS_FLAG_SATURATED));
  EXPECT_EQ(n.dropouts(), 2u);
  EXPECT_GE(n.outliers(), 2u);
}

TEST(ControllerServiceNode, HoldsWithoutReferenceThenControls) {
  ControllerServiceConfig cfg;
  ControllerServiceNode n(cfg);
  msg::Measurement m{};
  auto o = n.step(m);
  EXPECT_EQ(o.command.v_cmd_V, 0.0);
  EXPECT_EQ(o.status.mode, hasel_CONTROLLER_HOLD);
  msg::Reference r{};
  r.q_ref_m = 1e-3;
  n.on_reference(r);
  m.sample_time_ns = m.source_time_ns = kT;
  o = n.step(m);
  EXPECT_EQ(o.status.mode, hasel_CONTROLLER_CLOSED_LOOP);
  EXPECT_GT(o.command.v_cmd_V, 0.0);  // below the reference: raise the voltage
  EXPECT_NEAR(o.status.error_m, -1e-3, 1e-12);
  EXPECT_EQ(o.command.source_time_ns, kT);
}

// The stall tests feed a voltage monitor that reads 0 V throughout, which the amplifier-outage
// detector would rightly call an outage: it is off there (it has its own test below). They
// start at a raised stroke with one reference sample: the bumpless start and the reference
// timeout (their own tests below) are off too.
ControllerServiceConfig without_start_rules(ControllerServiceConfig c = {}) {
  c.bumpless_start = false;
  c.reference_timeout_s = 0;
  return c;
}
ControllerServiceConfig stall_only() {
  ControllerServiceConfig c = without_start_rules();
  c.resume_outage_periods = 0;
  return c;
}

// Gives the node the 0.5 mm plateau as its reference; returns a Measurement at stroke q.
msg::Measurement on_plateau_reference(ControllerServiceNode& n, double q_m) {
  msg::Reference r{};
  r.q_ref_m = 0.5e-3;
  n.on_reference(r);
  msg::Measurement m{};
  m.q_est_m = q_m;
  return m;
}

TEST(ControllerServiceNode, ReapproachesTheReferenceAfterAStall) {
  ControllerServiceConfig on_cfg = stall_only(), off_cfg = stall_only();
  off_cfg.resume_gap_periods = 0;  // off
  ControllerServiceNode on(on_cfg), off(off_cfg);
  msg::Reference r{};
  r.q_ref_m = 0.5e-3;
  msg::Measurement m{};
  m.q_est_m = 0.5e-3;
  for (auto* n : {&on, &off}) {
    n->on_reference(r);
    for (int k = 1; k <= 10; ++k) {
      m.sample_time_ns = m.source_time_ns = k * kT;
      n->step(m);
    }
  }
  EXPECT_EQ(on.resumes(), 0u);  // 1 ms apart: no stall
  // 60 ms without measurements; meanwhile the stroke fell to rest.
  m.sample_time_ns = m.source_time_ns = 70 * kT;
  m.q_est_m = 0;
  const double v_on = on.step(m).command.v_cmd_V, v_off = off.step(m).command.v_cmd_V;
  EXPECT_EQ(on.resumes(), 1u);
  EXPECT_TRUE(on.resuming());
  EXPECT_EQ(off.resumes(), 0u);
  EXPECT_LT(v_on, 0.5 * v_off) << "the resumed law should not see the whole 0.5 mm at once";
  EXPECT_LE(v_on, on_cfg.resume_slew_V_per_s * 1e-3 + 1e-9);  // rises from the monitor's 0 V
  // The re-approach lasts (pi/2) |d0| / rate = (pi/2) 0.5 mm / 5 mm/s = 157 ms, then the
  // reference is the scenario's; the command rises by at most the resume slew per period. The
  // stroke here follows the re-approach q_r = q_ref + d0 (1 + cos(pi u)) / 2 exactly.
  const double T = 0.5 * M_PI * 0.5e-3 / on_cfg.resume_rate_mps;
  double v_prev = v_on;
  for (int k = 71; k <= 70 + 156; ++k) {
    const double u = (k - 70) * 1e-3 / T;
    m.sample_time_ns = m.source_time_ns = k * kT;
    m.q_est_m = 0.5e-3 - 0.5e-3 * 0.5 * (1 + std::cos(M_PI * u));
    const double v = on.step(m).command.v_cmd_V;
    EXPECT_LE(v, v_prev + on_cfg.resume_slew_V_per_s * 1e-3 + 1e-9) << k;
    v_prev = v;
  }
  EXPECT_TRUE(on.resuming());
  m.sample_time_ns = m.source_time_ns = (70 + 158) * kT;
  m.q_est_m = 0.5e-3;
  on.step(m);
  EXPECT_FALSE(on.resuming());
  EXPECT_EQ(on.resumes(), 1u);
}

// Under load the stroke lags the re-approach (the law is late, the watchdog trips): a restart
// from the lagging stroke would begin again at zero speed, and in the real-time rig under load
// the approach crawled (0.5 s for 0.5 mm, the plateau missed by 56-280 um). A lag keeps the
// re-approach; a stroke that falls back below where it began restarts it.
TEST(ControllerServiceNode, AStrokeLaggingTheReapproachDoesNotRestartIt) {
  const auto stalled_node = [](ControllerServiceNode& n, double q_fallen) {
    msg::Measurement m = on_plateau_reference(n, 0.5e-3);
    for (int k = 1; k <= 10; ++k) {
      m.sample_time_ns = m.source_time_ns = k * kT;
      n.step(m);
    }
    m.sample_time_ns = m.source_time_ns = 70 * kT;
    m.q_est_m = q_fallen;
    n.step(m);
    return m;
  };
  ControllerServiceConfig cfg = stall_only();
  const double rate = cfg.resume_rate_mps;
  {
    ControllerServiceNode n(cfg);
    msg::Measurement m = stalled_node(n, 0.0);
    ASSERT_EQ(n.resumes(), 1u);
    // The stroke follows the re-approach 30 ms late: 150 um behind at its peak speed (3x the
    // re-anchor distance), 43 um when it ends.
    const double d0 = -0.5e-3, T = 0.5 * M_PI * 0.5e-3 / rate, lag = 0.030;
    double worst = 0;
    for (int k = 71; k <= 70 + 158; ++k) {
      const double t = (k - 70) * 1e-3;
      const double u = std::clamp((t - lag) / T, 0.0, 1.0), u_r = std::min(1.0, t / T);
      m.sample_time_ns = m.source_time_ns = k * kT;
      m.q_est_m = 0.5e-3 + d0 * 0.5 * (1 + std::cos(M_PI * u));
      worst =
          std::max(worst, std::abs(m.q_est_m - (0.5e-3 + d0 * 0.5 * (1 + std::cos(M_PI * u_r)))));
      n.step(m);
    }
    EXPECT_GT(worst, 2 * cfg.resume_reanchor_m) << "the test does not lag";
    EXPECT_FALSE(n.resuming()) << "a lagging stroke restarted the re-approach";
    EXPECT_EQ(n.resumes(), 1u);
  }
  {
    ControllerServiceNode n(cfg);
    msg::Measurement m = stalled_node(n, 0.2e-3);  // re-approach from 0.2 mm: 94 ms
    // The stroke falls back to 0.1 mm after 10 ms. A restart begins the command's rise again
    // from the measured voltage (the monitor reads 0 V here), so the command drops to one slew
    // step.
    const double step_V = cfg.resume_slew_V_per_s * 1e-3;
    double v_before = 0, v_at_fall = 0;
    for (int k = 71; k <= 80; ++k) {
      m.sample_time_ns = m.source_time_ns = k * kT;
      m.q_est_m = k < 80 ? 0.2e-3 : 0.1e-3;
      (k < 80 ? v_before : v_at_fall) = n.step(m).command.v_cmd_V;
    }
    EXPECT_GT(v_before, 3 * step_V) << "the test needs a command that has risen";
    EXPECT_LE(v_at_fall, step_V + 1e-9)
        << "a stroke below where the re-approach began must restart it";
    EXPECT_TRUE(n.resuming());
    EXPECT_EQ(n.resumes(), 1u);  // restarted, not a second stall
  }
}

// The amplifier stops applying the commands while the controller runs on (its watchdog, an
// e-stop): after resume_outage_periods samples with the monitor below half the last command
// the controller re-approaches from the stroke, its command rising from the measured voltage.
// A monitor that follows (lagging a step for a few periods, as the current limit makes it)
// starts nothing.
TEST(ControllerServiceNode, AnAmplifierNotFollowingStartsAReapproach) {
  ControllerServiceConfig cfg = without_start_rules();
  const double step_V = cfg.resume_slew_V_per_s * 1e-3;
  ControllerServiceNode n(cfg);
  msg::Measurement m = on_plateau_reference(n, 0.45e-3);
  double v = 0;
  int k = 1;
  for (; k <= 30; ++k) {  // the monitor follows the last command, 3 periods behind a step
    m.sample_time_ns = m.source_time_ns = k * kT;
    m.v_monitor_V = k <= 3 ? 0.0 : v;
    v = n.step(m).command.v_cmd_V;
  }
  ASSERT_GT(v, ControllerServiceNode::kOutageMinCommand_V)
      << "the test needs a command above the outage floor";
  EXPECT_EQ(n.resumes(), 0u);
  EXPECT_FALSE(n.resuming());
  // The amplifier's output falls to 0 V and stays there; the stroke falls meanwhile.
  double v_last = 0;
  for (int j = 0; j < cfg.resume_outage_periods; ++j, ++k) {
    m.sample_time_ns = m.source_time_ns = k * kT;
    m.v_monitor_V = 0.0;
    m.q_est_m = 0.3e-3;
    v_last = n.step(m).command.v_cmd_V;
  }
  EXPECT_EQ(n.resumes(), 1u);
  EXPECT_EQ(n.outages(), 1u);
  EXPECT_TRUE(n.resuming());
  EXPECT_LE(v_last, step_V + 1e-9) << "the command must rise from the measured 0 V";
  ControllerServiceConfig off = cfg;
  off.resume_outage_periods = 0;
  ControllerServiceNode n_off(off);
  on_plateau_reference(n_off, 0.45e-3);
  for (int j = 1; j <= 60; ++j) {
    m.sample_time_ns = m.source_time_ns = j * kT;
    m.v_monitor_V = 0.0;
    n_off.step(m);
  }
  EXPECT_EQ(n_off.resumes(), 0u);
}

// A short stall (a scheduling hiccup of 12 ms: the watchdog ramped the output to 0 V
// meanwhile) may return the command at once to the voltage the amplifier applied before it, up
// to the voltage that holds the reference; rising from 0 V at the resume slew lost a 4 mm
// plateau on the real-time rig. No floor from a reading older than kFloorMaxAge_s (a long
// stall, or a second stall before the amplifier followed again), and none when the references
// come back on the stalled sample.
TEST(ControllerServiceNode, AShortStallReturnsAtOnceToTheVoltageAppliedBeforeIt) {
  ControllerServiceConfig cfg = without_start_rules();
  const double step_V = cfg.resume_slew_V_per_s * 1e-3;
  struct Plateau {
    ControllerServiceNode n;
    msg::Measurement m;
    double v_applied;
    int64_t k;
  };
  // 30 samples on the plateau, the monitor following the command one period behind.
  const auto on_plateau = [](const ControllerServiceConfig& c) {
    Plateau p{ControllerServiceNode(c), {}, 0, 30};
    p.m = on_plateau_reference(p.n, 0.5e-3);
    double v = 0;
    for (int k = 1; k <= 30; ++k) {
      p.m.sample_time_ns = p.m.source_time_ns = k * kT;
      p.m.v_monitor_V = v;
      v = p.n.step(p.m).command.v_cmd_V;
    }
    p.v_applied = p.m.v_monitor_V;
    return p;
  };
  // A gap of `periods`; meanwhile the stroke fell and the output is at 0 V.
  const auto resume_after = [](Plateau& p, int64_t periods) {
    p.k += periods;
    p.m.sample_time_ns = p.m.source_time_ns = p.k * kT;
    p.m.q_est_m = 0.45e-3;
    p.m.v_monitor_V = 0.0;
    return p.n.step(p.m).command.v_cmd_V;
  };
  const auto v_star = [](const ControllerServiceNode& n) {
    double Q = 0, V = 0;
    n.law().equilibrium(control::RefSample{0.5e-3, 0, 0, -1}, &Q, &V);
    return V;
  };
  {
    Plateau p = on_plateau(cfg);
    ASSERT_GT(p.v_applied, 10 * step_V) << "the test needs a voltage well above one slew step";
    const double v = resume_after(p, 12);
    EXPECT_EQ(p.n.resumes(), 1u);
    EXPECT_GT(v, 10 * step_V) << "a 12 ms stall must not restart the rise from 0 V";
    EXPECT_LE(v, std::min(p.v_applied, v_star(p.n)) + 1e-9)
        << "above the voltage applied before the stall, or above V*, at once";
  }
  {
    Plateau p = on_plateau(cfg);
    const int64_t long_gap =
        static_cast<int64_t>(std::ceil(ControllerServiceNode::kFloorMaxAge_s / 1e-3)) + 5;
    EXPECT_LE(resume_after(p, long_gap), step_V + 1e-9) << "a long stall: rise from the monitor";
  }
  {
    Plateau p = on_plateau(cfg);
    resume_after(p, 60);  // the amplifier not following since (the monitor at 0 V)
    EXPECT_LE(resume_after(p, 60), 2 * step_V + 1e-9)
        << "a second stall 120 ms after the last reading: rise from the monitor";
    EXPECT_EQ(p.n.resumes(), 2u);
  }
  {
    ControllerServiceConfig lost = cfg;
    lost.reference_timeout_s = 0.005;  // lost during the stall, back on the stalled sample
    Plateau p = on_plateau(lost);
    msg::Reference r{};
    r.q_ref_m = 0.5e-3;
    r.sample_time_ns = (p.k + 12) * kT;
    p.n.on_reference(r);
    EXPECT_LE(resume_after(p, 12), step_V + 1e-9) << "references back: no floor";
  }
}

TEST(ControllerServiceNode, AStallOfTheProcessItselfIsSeenOnTheWallClock) {
  // After SIGSTOP / SIGCONT the queued samples arrive in a burst, 1 ms apart in sample time:
  // the first ones still show the stroke on the plateau, then it has fallen. The wall clock
  // of the processing shows the stall; the fallen stroke re-anchors the re-approach.
  ControllerServiceConfig cfg = stall_only();
  ControllerServiceNode n(cfg);
  msg::Measurement m = on_plateau_reference(n, 0.5e-3);
  int64_t wall = 1'000'000'000;
  for (int k = 1; k <= 10; ++k) {
    m.sample_time_ns = m.source_time_ns = k * kT;
    n.step(m, wall += kT);
  }
  wall += 60 * kT;                                // stopped for 60 ms
  m.sample_time_ns = m.source_time_ns = 11 * kT;  // the first queued sample: not fallen yet
  n.step(m, wall);
  EXPECT_EQ(n.resumes(), 1u);
  EXPECT_TRUE(n.resuming());
  double v_max = 0;
  for (int k = 12; k <= 30; ++k) {  // the rest of the burst: the stroke has fallen to 0
    m.sample_time_ns = m.source_time_ns = k * kT;
    m.q_est_m = 0;
    v_max = std::max(v_max, n.step(m, wall += 10'000).command.v_cmd_V);
  }
  EXPECT_TRUE(n.resuming());
  EXPECT_LE(v_max, 21 * cfg.resume_slew_V_per_s * 1e-3 + 1e-9)
      << "the command must stay slew-limited";
  EXPECT_EQ(n.resumes(), 1u);  // one stall, re-anchored, not a second one
}

// A controller that starts while the actuator is held up (at 4 mm and 4 kV by its predecessor)
// commands the measured voltage first, then re-approaches the reference; without the rule the
// law sees a discharged integral and the full error and saturates.
TEST(ControllerServiceNode, ABumplessStartCommandsThePresentOutput) {
  ControllerServiceConfig cfg;
  cfg.controller.integral_action = true;
  cfg.controller.gains.Ki_ohm_per_F = 1e9;
  ControllerServiceConfig off = cfg;
  off.bumpless_start = false;
  ControllerServiceNode on(cfg), plain(off);
  for (auto* n : {&on, &plain}) {
    msg::Reference r{};
    r.q_ref_m = 5e-3;
    n->on_reference(r);
  }
  msg::Measurement m{};
  m.q_est_m = 4e-3;
  m.v_monitor_V = 4000.0;
  m.Q_est_C = on.law().model().capacitance(4e-3) * 4000.0;
  const double v_on = on.step(m).command.v_cmd_V;
  const double v_plain = plain.step(m).command.v_cmd_V;
  EXPECT_TRUE(on.bumpless_started());
  EXPECT_TRUE(on.resuming());
  EXPECT_NEAR(v_on, 4000.0, cfg.resume_slew_V_per_s * 1e-3 + 1.0)
      << "the first command is the present output";
  EXPECT_FALSE(plain.bumpless_started());
  EXPECT_GT(std::fabs(v_plain - 4000.0), 100.0)
      << "without the rule the first command jumps (test premise)";
  // From rest at the run's start nothing changes (a step reference included): the same command
  // as without the rule.
  ControllerServiceNode rest_on(cfg), rest_off(off);
  msg::Measurement z{};
  for (auto* n : {&rest_on, &rest_off}) {
    msg::Reference r{};
    r.q_ref_m = 1e-3;
    n->on_reference(r);
  }
  EXPECT_EQ(rest_on.step(z).command.v_cmd_V, rest_off.step(z).command.v_cmd_V);
  EXPECT_FALSE(rest_on.bumpless_started());
  // Started mid-run at rest off the reference (restarted after the output fell to 0 V, the
  // reference on a 4 mm plateau): a re-approach from 0 V, the command slew-limited, where the
  // law alone saturates.
  ControllerServiceNode fallen_on(cfg), fallen_off(off);
  for (auto* n : {&fallen_on, &fallen_off}) {
    msg::Reference r{};
    r.q_ref_m = 4e-3;
    n->on_reference(r);
    n->set_started_mid_run(true);
  }
  const double v_fallen_on = fallen_on.step(z).command.v_cmd_V;
  EXPECT_TRUE(fallen_on.bumpless_started());
  EXPECT_TRUE(fallen_on.resuming());
  EXPECT_LE(v_fallen_on, cfg.resume_slew_V_per_s * 1e-3 + 1e-9);
  EXPECT_GT(fallen_off.step(z).command.v_cmd_V, 1000.0)
      << "without the rule the first command jumps (test premise)";
}

TEST(IdaPbcController, InitialiseOutputSetsTheIntegralForThePresentVoltage) {
  control::ControllerConfig c;
  c.integral_action = true;
  c.gains.Ki_ohm_per_F = 1e9;
  control::IdaPbcController law(model::default_rig_params(), c);
  control::ControlInput in;
  in.q_m = 3e-3;
  in.Q_C = law.model().capacitance(3e-3) * 3000.0;
  in.ref.q_m = 3e-3;
  in.ref_lead = in.ref;
  ASSERT_TRUE(law.initialise_output(in, 3000.0));
  EXPECT_NEAR(law.step(in).v_cmd_V, 3000.0, 1e-6);
  control::ControllerConfig no_ia = c;
  no_ia.integral_action = false;
  control::IdaPbcController p(model::default_rig_params(), no_ia);
  EXPECT_FALSE(p.initialise_output(in, 3000.0)) << "without IA no state can carry the output";
}

// A reference older than reference_timeout_s: hold the last stroke (zero rates), mode HOLD,
// counted; fresh references again: closed loop, re-approach from the measured stroke.
TEST(ControllerServiceNode, ALostReferenceHoldsPositionAndIsReported) {
  ControllerServiceConfig cfg;
  cfg.bumpless_start = false;
  cfg.resume_outage_periods = 0;  // the monitor reads 0 V here
  ControllerServiceNode n(cfg);
  msg::Reference r{};
  r.q_ref_m = 1e-3;
  r.dq_ref_mps = 2e-3;  // a ramp: held still once lost
  msg::Measurement m{};
  m.q_est_m = 1e-3;
  int k = 0;
  for (; k < 50; ++k) {
    r.sample_time_ns = m.sample_time_ns = m.source_time_ns = k * kT;
    n.on_reference(r);
    EXPECT_EQ(n.step(m).status.mode, hasel_CONTROLLER_CLOSED_LOOP);
  }
  const int64_t last_ref = r.sample_time_ns;
  msg::ControllerStatus st{};
  for (; k < 250; ++k) {
    m.sample_time_ns = m.source_time_ns = k * kT;
    st = n.step(m).status;
    const bool lost =
        m.sample_time_ns - last_ref > static_cast<int64_t>(cfg.reference_timeout_s * 1e9);
    ASSERT_EQ(n.reference_lost(), lost) << "k = " << k;
  }
  EXPECT_EQ(st.mode, hasel_CONTROLLER_HOLD);
  EXPECT_NEAR(st.error_m, 0.0, 1e-12) << "holds the last reference's stroke";
  EXPECT_EQ(n.reference_losses(), 1u);
  const auto resumes = n.resumes();
  r.q_ref_m = 2e-3;
  r.sample_time_ns = m.sample_time_ns = k * kT;
  n.on_reference(r);
  EXPECT_EQ(n.step(m).status.mode, hasel_CONTROLLER_CLOSED_LOOP);
  EXPECT_EQ(n.resumes(), resumes + 1);
  EXPECT_TRUE(n.resuming());
}

TEST(AmplifierOutputNode, ZeroUnlessActiveAndLimits) {
  AmplifierOutputConfig cfg;
  AmplifierOutputNode a(cfg);
  a.on_command(cmd(3000, 0), 0);
  EXPECT_EQ(a.step(0).dac.dac_V, 0.0);  // inactive
  a.activate(0);
  a.on_command(cmd(3000, kT), kT);
  auto o = a.step(kT);
  EXPECT_NEAR(o.dac.dac_V, 3.0, 1e-12);
  EXPECT_EQ(o.status.state, hasel_AMPLIFIER_ACTIVE);
  EXPECT_FALSE(a.on_command(cmd(50000, 2 * kT), 2 * kT));  // above v_max: an error, not 10 kV
  EXPECT_FALSE(a.on_command(cmd(-1, 2 * kT), 2 * kT));
  EXPECT_NEAR(a.step(2 * kT).dac.dac_V, 3.0, 1e-12);  // the previous target stays
  EXPECT_FALSE(a.on_command(cmd(std::nan(""), 3 * kT), 3 * kT));
  EXPECT_FALSE(a.on_command(cmd(std::numeric_limits<double>::infinity(), 3 * kT), 3 * kT));
  EXPECT_FALSE(a.on_command(cmd(1000, 0), 100 * kT));  // stale
  EXPECT_EQ(a.rejected(), 5u);
  EXPECT_EQ(a.rejected_value(), 4u);
  EXPECT_EQ(a.rejected_time(), 1u);
}

// [now - stale, now + future]: the bounds inclusive, the extremes of int64 without overflow
// (UBSan would flag the subtraction in 64 bits).
TEST(AmplifierOutputNode, TimestampWindowWithoutOverflow) {
  AmplifierOutputConfig cfg;
  AmplifierOutputNode a(cfg);
  const int64_t now = 1'700'000'000'000'000'000;
  a.activate(now);
  EXPECT_TRUE(a.on_command(cmd(100, now - cfg.stale_periods * kT), now));
  EXPECT_FALSE(a.on_command(cmd(100, now - cfg.stale_periods * kT - 1), now));
  EXPECT_TRUE(a.on_command(cmd(100, now + cfg.future_periods * kT), now));
  EXPECT_FALSE(a.on_command(cmd(100, now + cfg.future_periods * kT + 1), now));
  EXPECT_FALSE(a.on_command(cmd(100, now + 3'600'000'000'000), now));  // an hour ahead
  EXPECT_FALSE(a.on_command(cmd(100, std::numeric_limits<int64_t>::min()), now));
  EXPECT_FALSE(a.on_command(cmd(100, std::numeric_limits<int64_t>::max()), now));
  EXPECT_FALSE(a.on_command(cmd(100, 0), std::numeric_limits<int64_t>::min()));
  EXPECT_EQ(a.rejected_time(), 6u);
  EXPECT_EQ(a.rejected(), 6u);
}

// The writer check: unauthorised writers always rejected; the first accepted writer is pinned
// and a second one rejected while the first keeps the watchdog fed; after the watchdog trips
// (the pinned writer fell silent: a dead controller) a new writer takes over.
TEST(AmplifierOutputNode, OnlyThePinnedAuthorisedWriterCommands) {
  AmplifierOutputConfig cfg;
  AmplifierOutputNode a(cfg);
  a.activate(0);
  const CommandWriter ctl{11, true}, rogue{22, true}, anon{33, false};
  EXPECT_FALSE(a.on_command(cmd(9000, 0), 0, anon));
  EXPECT_TRUE(a.on_command(cmd(2000, 0), 0, ctl));
  EXPECT_EQ(a.pinned_writer(), 11u);
  a.step(0);
  int64_t t = 0;
  for (int k = 1; k <= 5; ++k) {
    t = k * kT;
    EXPECT_FALSE(a.on_command(cmd(9000, t), t, rogue));
    EXPECT_TRUE(a.on_command(cmd(2000, t), t, ctl));
    EXPECT_NEAR(a.step(t).status.output_V, 2000, 1e-6);
  }
  EXPECT_EQ(a.rejected_writer(), 6u);
  const auto st = a.step(t).status;
  EXPECT_EQ(st.rejected_writer, 6u);
  EXPECT_EQ(st.rejected_commands, 6u);
  // The status names the last rejection while the output stays active (not overwritten by
  // "active" at the next step).
  EXPECT_EQ(std::string(dds::get_string(st.reason)), "rejected command from a second writer");
  // The controller stalls: the watchdog trips and releases the pin, but for
  // kRepinGracePeriods only the controller may take it again; a rogue writing meanwhile is
  // rejected, and the controller coming back is pinned again.
  for (int k = 6; k <= 6 + cfg.watchdog_periods + 1; ++k) a.step(t = k * kT);
  EXPECT_EQ(a.state(), hasel_AMPLIFIER_WATCHDOG);
  EXPECT_EQ(a.pinned_writer(), 0u);
  const int64_t tripped = t;
  t += kT;
  EXPECT_FALSE(a.on_command(cmd(9000, t), t, rogue));
  EXPECT_EQ(std::string(dds::get_string(a.step(t).status.reason)),
            "rejected command from a second writer while the pinned one may come back");
  EXPECT_TRUE(a.on_command(cmd(2000, t), t, ctl));
  EXPECT_EQ(a.pinned_writer(), 11u);
  // Now it dies: after the trip and the grace a new writer (a restarted controller) takes over.
  for (int64_t k = t / kT + 1; k <= t / kT + cfg.watchdog_periods + 1; ++k) a.step(k * kT);
  t += (cfg.watchdog_periods + 1) * kT;
  EXPECT_EQ(a.state(), hasel_AMPLIFIER_WATCHDOG);
  const CommandWriter restarted{44, true};
  t += kT;
  EXPECT_FALSE(a.on_command(cmd(1000, t), t, restarted)) << "within the grace";
  t = std::max(t, tripped) + AmplifierOutputNode::kRepinGracePeriods * kT + kT;
  for (int64_t k = 0; k < 3; ++k) a.step(t);
  EXPECT_TRUE(a.on_command(cmd(1000, t), t, restarted));
  EXPECT_EQ(a.pinned_writer(), 44u);
}

// The slew limit bounds dV/dt at the output however late an update comes, and after a gap
// longer than the DAC deadline (this process stopped; the DAC side fell back to 0 V) the
// output rises from 0 V, not from where it was.
TEST(AmplifierOutputNode, SlewIsARealBoundAndAGapRestartsFromZero) {
  AmplifierOutputConfig cfg;
  AmplifierOutputNode a(cfg);
  a.activate(0);
  const double step_V = cfg.slew_V_per_s * 1e-3;
  a.on_command(cmd(10000, 0), 0);
  double prev = 0;
  int64_t t = 0;
  for (int k = 0; k < 20; ++k) {
    t = k * kT;
    a.on_command(cmd(10000, t), t);
    const double v = a.step(t).status.output_V;
    EXPECT_LE(v - prev, step_V + 1e-6) << "k = " << k;
    prev = v;
  }
  EXPECT_NEAR(prev, 10000, 1e-6);
  // A 200 ms gap: first update after it starts from 0 V and rises by one period's slew.
  t += 200 * kT;
  a.on_command(cmd(10000, t), t);
  EXPECT_NEAR(a.step(t).status.output_V, step_V, 1e-6);
  EXPECT_EQ(a.dac_gaps(), 1u);
  // A late update within the deadline: at most one period's slew, not dt's.
  a.on_command(cmd(10000, t + 3 * kT), t + 3 * kT);
  EXPECT_NEAR(a.step(t + 3 * kT).status.output_V, 2 * step_V, 1e-6);
}

TEST(AmplifierOutputNode, SlewLimit) {
  AmplifierOutputConfig cfg;
  cfg.slew_V_per_s = 1e6;  // 1 kV per ms
  AmplifierOutputNode a(cfg);
  a.activate(0);
  a.on_command(cmd(5000, 0), 0);
  EXPECT_NEAR(a.step(0).status.output_V, 1000, 1e-6);
  a.on_command(cmd(5000, kT), kT);
  EXPECT_NEAR(a.step(kT).status.output_V, 2000, 1e-6);
}

TEST(AmplifierOutputNode, WatchdogRampsToZeroAndRecovers) {
  AmplifierOutputConfig cfg;
  AmplifierOutputNode a(cfg);
  a.activate(0);
  a.on_command(cmd(8000, 0), 0);
  a.step(0);
  int64_t t = 0;
  int periods_to_zero = 0;
  for (int k = 1; k <= 20; ++k) {
    t = k * kT;
    const auto o = a.step(t);
    if (o.dac.dac_V == 0.0) {
      periods_to_zero = k;
      EXPECT_EQ(o.status.state, hasel_AMPLIFIER_WATCHDOG);
      break;
    }
  }
  EXPECT_GT(periods_to_zero, 0);
  EXPECT_LE(periods_to_zero, 10);
  EXPECT_EQ(a.watchdog_trips(), 1u);
  a.on_command(cmd(1000, t + kT), t + kT);
  EXPECT_EQ(a.step(t + kT).status.state, hasel_AMPLIFIER_ACTIVE);
}

// Real time activates the amplifier at RUNNING, before the plant's first tick: the watchdog is
// armed by the first accepted command. Until then the output is exactly 0 V and no trip is
// counted however long the wait; after it, a silence of watchdog_periods trips as before.
TEST(AmplifierOutputNode, WatchdogArmedByTheFirstCommand) {
  AmplifierOutputConfig cfg;
  AmplifierOutputNode a(cfg);
  a.activate(0);
  int64_t t = 0;
  for (int k = 0; k <= 50 * cfg.watchdog_periods; ++k) {
    t = k * kT;
    const auto o = a.step(t);
    EXPECT_EQ(o.dac.dac_V, 0.0) << "k = " << k;
    EXPECT_EQ(o.status.state, hasel_AMPLIFIER_ACTIVE) << "k = " << k;
  }
  EXPECT_EQ(a.watchdog_trips(), 0u);
  // A rejected command does not arm it either.
  EXPECT_FALSE(a.on_command(cmd(std::nan(""), t), t));
  a.step(t += (cfg.watchdog_periods + 1) * kT);
  EXPECT_EQ(a.watchdog_trips(), 0u);
  t += kT;
  ASSERT_TRUE(a.on_command(cmd(2000, t), t));
  EXPECT_NEAR(a.step(t).status.output_V, 2000, 1e-6);
  for (int k = 1; k <= cfg.watchdog_periods + 1; ++k) a.step(t + k * kT);
  EXPECT_EQ(a.state(), hasel_AMPLIFIER_WATCHDOG);
  EXPECT_EQ(a.watchdog_trips(), 1u);
}

TEST(AmplifierOutputNode, EStopIsLatched) {
  AmplifierOutputConfig cfg;
  cfg.actuator_id = 2;
  AmplifierOutputNode a(cfg);
  a.activate(0);
  a.on_command(
      [] {
        auto c = cmd(4000, 0);
        c.actuator_id = 2;
        return c;
      }(),
      0);
  a.step(0);
  msg::EStop e{};
  e.actuator_id = 7;  // another actuator: ignored
  e.latched = true;
  a.on_estop(e);
  EXPECT_FALSE(a.estopped());
  e.actuator_id = hasel_ALL_ACTUATORS;
  a.on_estop(e);
  EXPECT_TRUE(a.estopped());
  int64_t t = 0;
  for (int k = 1; k < 10; ++k) a.step(t = k * kT);
  auto c = cmd(4000, t);
  c.actuator_id = 2;
  a.on_command(c, t);
  a.activate(t);
  const auto o = a.step(t + kT);
  EXPECT_EQ(o.dac.dac_V, 0.0);
  EXPECT_EQ(o.status.state, hasel_AMPLIFIER_ESTOP);
}

TEST(PlantSimulatorNode, DrivesModelAndQuantises) {
  PlantSimulatorConfig cfg;
  cfg.sensors.q_noise_m = 0;
  cfg.sensors.i_noise_A = 0;
  cfg.sensors.v_noise_V = 0;
  cfg.plant.load_changes = {{0.01, 0.3}};
  PlantSimulatorNode p(cfg);
  auto o = p.step(0, 0);
  EXPECT_EQ(o.adc.laser_V, 0.0);
  msg::DacCommand d{};
  d.dac_V = 5.0;
  for (uint64_t k = 1; k <= 30; ++k) {
    p.on_dac(d);
    o = p.step(k, static_cast<int64_t>(k) * kT);
    if (k == 10) {
      ASSERT_EQ(o.load_events.size(), 1u);
      EXPECT_NEAR(o.load_events[0].new_mass_kg, 0.3, 1e-12);
    }
  }
  EXPECT_NEAR(o.truth.v_applied_V, 5000, 1e-6);
  EXPECT_GT(o.truth.q_m, 0.0);
  const double lsb = 20.0 / 65536;
  EXPECT_NEAR(std::remainder(o.adc.laser_V, lsb), 0.0, 1e-12);
  EXPECT_NEAR(o.adc.laser_V, o.truth.q_m / 1e-3, lsb);
  EXPECT_NEAR(o.adc.voltage_monitor_V, 5.0, lsb);
  EXPECT_EQ(p.adc(50.0), 10.0 - lsb);  // clipped at the rail
}

// The DAC deadline: a DacCommand held for dac_deadline_periods steps without a new one falls
// back to 0 V (the applied voltage follows at the amplifier's current limit); a new command
// restores it.
TEST(PlantSimulatorNode, DacDeadlineFallsBackToZero) {
  PlantSimulatorConfig cfg;
  PlantSimulatorNode p(cfg);
  msg::DacCommand d{};
  d.dac_V = 4.0;
  p.step(0, 0);
  uint64_t k = 1;
  for (; k <= 20; ++k) {
    p.on_dac(d);
    p.step(k, 0);
  }
  EXPECT_EQ(p.dac_V(), 4.0);
  int zero_after = -1;
  for (int j = 1; j <= 20; ++j, ++k) {
    const auto o = p.step(k, 0);
    if (j < cfg.dac_deadline_periods) {
      EXPECT_EQ(p.dac_V(), 4.0) << "j = " << j;
    }
    if (zero_after < 0 && o.truth.v_applied_V == 0.0) zero_after = j;
  }
  EXPECT_EQ(p.dac_V(), 0.0);
  EXPECT_EQ(p.dac_deadline_trips(), 1u);
  ASSERT_GT(zero_after, 0) << "the applied voltage never reached 0 V";
  EXPECT_LE(zero_after, 10) << "applied voltage at 0 V within 10 periods of the last command";
  p.on_dac(d);
  p.step(k, 0);
  EXPECT_EQ(p.dac_V(), 4.0);
}

TEST(PlantSimulatorNode, SameSeedSameFrames) {
  PlantSimulatorConfig cfg;
  PlantSimulatorNode a(cfg), b(cfg);
  for (uint64_t k = 0; k < 20; ++k) {
    EXPECT_EQ(a.step(k, 0).adc.laser_V, b.step(k, 0).adc.laser_V);
  }
}
