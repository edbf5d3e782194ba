// Estimators against simulated truth with sensor noise: an open-loop run of the default rig
// driven by a multi-sine voltage (so that q, p and Q all move), sampled at 1 kHz.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "hasel/control/nodes.hpp"
#include "hasel/model/model_file.hpp"
#include "hasel/sim/simulator.hpp"

using namespace hasel;
using namespace hasel::control;

namespace {
struct Truth {
  std::vector<double> t, q, v, Q, V, i_avg;
};

const Truth& truth() {
  static const Truth tr = [] {
    Truth o;
    const auto p = model::default_rig_params();
    sim::SimOptions opt;
    opt.rtol = 1e-7;
    sim::Simulator s(p, 0.2, opt);
    const double T = 1e-3;
    double Q_prev = 0;
    for (int k = 0; k <= 3000; ++k) {
      const double t = k * T;
      s.advance_to(t);
      const auto x = s.state();
      o.t.push_back(t);
      o.q.push_back(x.q);
      o.v.push_back(x.p / 0.2);
      o.Q.push_back(x.Q);
      o.V.push_back(s.voltage());
      o.i_avg.push_back(k == 0 ? 0 : (x.Q - Q_prev) / T);
      Q_prev = x.Q;
      // 4 kV +- 1 kV at 2 and 9 Hz: a few mm/s of velocity
      const double V = 4000 + 700 * std::sin(2 * M_PI * 2 * t) + 300 * std::sin(2 * M_PI * 9 * t);
      s.set_voltage(t < 0.05 ? 0.0 : V);
    }
    return o;
  }();
  return tr;
}

double rms(const std::vector<double>& a) {
  double s = 0;
  for (double x : a) s += x * x;
  return std::sqrt(s / a.size());
}
}  // namespace

TEST(Estimator, KalmanVelocityTracksTruthUnderLaserNoise) {
  const auto& tr = truth();
  const auto p = model::default_rig_params();
  SensorAcquisition sens(SensorConfig{});  // 1 um laser noise
  for (bool use_model : {true, false}) {
    KalmanConfig kc;
    kc.use_model = use_model;
    MomentumKalman kf(p, 0.2, kc);
    kf.reset(0, 0);
    std::vector<double> err, ref, qerr;
    for (std::size_t k = 1; k < tr.t.size(); ++k) {
      const auto s = sens.acquire({tr.t[k], tr.q[k], tr.i_avg[k], tr.V[k]});
      // the charge that acted over the last period (what the node passes: C(q) V_cmd)
      kf.update(s.t_s, s.q_m, tr.Q[k - 1]);
      if (tr.t[k] < 0.5) continue;
      err.push_back(kf.velocity() - tr.v[k]);
      ref.push_back(tr.v[k]);
      qerr.push_back(kf.q() - tr.q[k]);
    }
    EXPECT_LT(rms(err), 0.1 * rms(ref)) << "use_model=" << use_model;
    EXPECT_LT(rms(qerr), 1e-6) << "the filtered q must beat the raw 1 um noise";
    EXPECT_NEAR(kf.momentum(), 0.2 * kf.velocity(), 1e-15);
  }
}

TEST(Estimator, FilteredDifferentiatorTracksTruthWithLag) {
  const auto& tr = truth();
  SensorAcquisition sens(SensorConfig{});
  FilteredDifferentiator d(60.0);
  d.reset(0, 0);
  std::vector<double> err, ref;
  for (std::size_t k = 1; k < tr.t.size(); ++k) {
    const auto s = sens.acquire({tr.t[k], tr.q[k], tr.i_avg[k], tr.V[k]});
    d.update(s.t_s, s.q_m);
    if (tr.t[k] < 0.5) continue;
    err.push_back(d.velocity() - tr.v[k]);
    ref.push_back(tr.v[k]);
  }
  EXPECT_LT(rms(err), 0.25 * rms(ref));
}

TEST(Estimator, ChargeFromCapacitanceAndFromCurrentIntegration) {
  const auto& tr = truth();
  const auto p = model::default_rig_params();
  SensorConfig sc;
  // A monitor offset: pure integration drifts by 1 uC/s (~ Q itself within a second); the
  // drift correction leaves a bias of offset / (2 pi f_c) = 32 nC at 5 Hz (~2 % of Q here).
  sc.i_offset_A = 1e-6;
  SensorAcquisition sens(sc);
  ChargeEstimator cap(p, ChargeMode::kCapacitance), integ(p, ChargeMode::kCurrentIntegration);
  ChargeEstimator raw(p, ChargeMode::kCurrentIntegration, 0.0);  // no drift correction
  for (auto* e : {&cap, &integ, &raw}) e->reset(0, 0);
  double worst_cap = 0, worst_int = 0, raw_err = 0;
  for (std::size_t k = 1; k < tr.t.size(); ++k) {
    const auto s = sens.acquire({tr.t[k], tr.q[k], tr.i_avg[k], tr.V[k]});
    for (auto* e : {&cap, &integ, &raw}) e->update(s.t_s, s.q_m, s.i_A, s.v_monitor_V);
    if (tr.t[k] < 0.5) continue;
    const double Q = tr.Q[k];
    worst_cap = std::max(worst_cap, std::fabs(cap.charge() - Q) / Q);
    worst_int = std::max(worst_int, std::fabs(integ.charge() - Q) / Q);
    raw_err = std::fabs(raw.charge() - Q) / Q;
  }
  EXPECT_LT(worst_cap, 0.01);
  EXPECT_LT(worst_int, 0.05);
  EXPECT_GT(raw_err, 3 * worst_int) << "the drift correction must matter with an offset";
}

TEST(Estimator, NonFiniteMeasurementsAreRejectedAndTheStateKept) {
  const auto p = model::default_rig_params();
  MomentumKalman kf(p, 0.2, KalmanConfig{});
  kf.reset(1e-3, 0);
  EXPECT_TRUE(kf.update(1e-3, 1e-3, 1e-7));
  const double q = kf.q();
  EXPECT_FALSE(kf.update(2e-3, std::nan(""), 1e-7));
  EXPECT_EQ(kf.q(), q);
  EXPECT_TRUE(kf.update(3e-3, 1e-3, 1e-7));
  EXPECT_TRUE(std::isfinite(kf.velocity()));
}

// A 250 Hz rig (4 ms periods) with a 20 ms stall, then a drive switching between 0 and 10 kV
// every period (what a controller fed a bad estimate did): the prediction's midpoint steps of
// at most 1 ms keep the filter on the stroke. In one step per period it diverged (to 1e8 m
// within a second, Fleet.RealtimeFourActuatorsTrackAndReportDeadlines), and the controller
// then drove the actuator between 0 and 10 kV for the rest of the run.
TEST(Estimator, KalmanFollowsTheStrokeAt250HzThroughAStallAndABangBangDrive) {
  const auto p = model::default_rig_params();
  const model::HaselModel m(p, 0.2);
  sim::SimOptions opt;
  opt.rtol = 1e-7;
  sim::Simulator s(p, 0.2, opt);
  MomentumKalman kf(p, 0.2, KalmanConfig{});
  kf.reset(0, 0);
  const double T = 4e-3;
  double V_prev = 0, worst_q = 0;
  int updates = 0;
  for (int k = 1; k <= 250; ++k) {
    const double t = k * T;
    const double V = t < 0.3 ? 2200.0 : t < 0.7 ? (k % 2 ? 10000.0 : 0.0) : 2200.0;
    s.advance_to(t);
    const double q = s.state().q;
    const bool stalled = t > 0.3 && t <= 0.32;  // no sample for 20 ms
    if (!stalled) {
      const double qc = std::clamp(kf.q(), 0.0, 0.98 * m.full_zip_stroke());
      ASSERT_TRUE(kf.update(t, q, m.capacitance(qc) * V_prev));
      ++updates;
      ASSERT_TRUE(std::isfinite(kf.q()) && std::isfinite(kf.velocity())) << "t " << t;
      worst_q = std::max(worst_q, std::abs(kf.q() - q));
      V_prev = V;
    }
    s.set_voltage(V);
  }
  EXPECT_GT(updates, 240);
  EXPECT_LT(worst_q, 50e-6) << "the estimate left the stroke";
  EXPECT_EQ(kf.resets(), 0u) << "the steps alone keep it: no restart needed";
}

// A filter whose prediction lands far from the measurement (more than 5 mm) or whose speed
// reaches 5 m/s has diverged: it starts again at rest at the measured stroke, and counts it.
TEST(Estimator, ADivergedKalmanRestartsAtTheMeasurementAndCountsIt) {
  const auto p = model::default_rig_params();
  MomentumKalman kf(p, 0.2, KalmanConfig{});
  kf.reset(1e-3, 0);
  for (int k = 1; k <= 10; ++k) ASSERT_TRUE(kf.update(k * 1e-3, 1e-3, 3e-7));
  EXPECT_EQ(kf.resets(), 0u);
  EXPECT_TRUE(kf.update(11e-3, 7e-3, 3e-7));  // 6 mm away within 1 ms
  EXPECT_EQ(kf.resets(), 1u);
  EXPECT_EQ(kf.q(), 7e-3);
  EXPECT_EQ(kf.velocity(), 0.0);
  EXPECT_TRUE(kf.update(12e-3, 7e-3, 3e-7));  // and goes on from there
  EXPECT_EQ(kf.resets(), 1u);
  EXPECT_NEAR(kf.q(), 7e-3, 5e-6);
}
