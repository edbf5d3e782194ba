// The quasi-static model of the two catalogue effects added last (amplifier_current_limit,
// hysteresis): neutral limits, their signatures, exact Jet gradients. Header-only use of the
// augmented integrator (no diagnosis library).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>

#include "hasel/discrepancy/augmented.hpp"
#include "hasel/identify/synthetic.hpp"
#include "hasel/sim/simulator.hpp"

namespace hd = hasel::discrepancy;
namespace hi = hasel::identify;
using hd::Effect;
using hd::EffectParamId;

namespace {

constexpr double kRate = 200.0, kMass = 0.2;

hd::EffectParams with(Effect e, std::vector<std::pair<EffectParamId, double>> v) {
  hd::EffectParams p;
  p.enable(e);
  for (auto [id, x] : v) p[id] = x;
  return p;
}

/// The fit record of the discrepancy suite (synthetic_record profile 0): trapezoids to 5 kV
/// (0.05 D .. 0.35 D) and 3 kV (0.5 D .. 0.75 D), 50 ms ramps.
struct Profile {
  std::vector<double> t, v;
};
Profile steps(double D, double volts = 5000) {
  Profile p;
  const double ramp = 0.05;
  auto trap = [&](double x, double a, double b, double level) {
    if (x <= a || x >= b + ramp) return 0.0;
    if (x < a + ramp) return level * (x - a) / ramp;
    if (x <= b) return level;
    return level * (1.0 - (x - b) / ramp);
  };
  const auto n = static_cast<std::size_t>(std::lround(D * kRate)) + 1;
  for (std::size_t k = 0; k < n; ++k) {
    const double x = static_cast<double>(k) / kRate;
    p.t.push_back(x);
    p.v.push_back(trap(x, 0.05 * D, 0.35 * D, volts) + trap(x, 0.5 * D, 0.75 * D, 0.6 * volts));
  }
  return p;
}

}  // namespace

TEST(EffectsModel, LargeCurrentLimitAndZeroHysteresisForceAreNominal) {
  const auto truth = hi::synthetic_truth();
  const auto [t, v] = steps(4.0);
  const auto ref = hd::simulate_augmented<double>(truth, {}, kMass, t, v);
  hd::EffectParams e = with(Effect::kAmplifierCurrentLimit, {{EffectParamId::kIMax, 1.0}});
  e.enable(Effect::kHysteresis);
  e[EffectParamId::kHystF] = 0.0;
  const auto aug = hd::simulate_augmented<double>(truth, e, kMass, t, v);
  double worst_q = 0, worst_i = 0, imax = 0;
  for (std::size_t k = 0; k < t.size(); ++k) {
    worst_q = std::max(worst_q, std::abs(aug.q[k] - ref.q[k]));
    worst_i = std::max(worst_i, std::abs(aug.i[k] - ref.i[k]));
    imax = std::max(imax, std::abs(ref.i[k]));
  }
  std::printf("electrode-voltage state vs first-order r C: |dq| %.3g m, |di| %.3g A of %.3g A\n",
              worst_q, worst_i, imax);
  EXPECT_LT(worst_q, 1e-9);
  // The limit's electrode-voltage state carries the r C lag that the first-order V_c = V - r i
  // leaves out; at the kinks of the input that moves a sample's current by a fraction of the
  // 2 uA noise of the suite.
  EXPECT_LT(worst_i, 1e-6);
  EXPECT_EQ(aug.newton_failures, 0);
}

TEST(EffectsModel, CurrentLimitClipsTheCurrentAndDelaysTheStroke) {
  const auto truth = hi::synthetic_truth();
  const auto [t, v] = steps(10.0);
  const auto ref = hd::simulate_augmented<double>(truth, {}, kMass, t, v);
  const double I = 40e-6;
  const auto lim = hd::simulate_augmented<double>(
      truth, with(Effect::kAmplifierCurrentLimit, {{EffectParamId::kIMax, I}}), kMass, t, v);
  double i_ref = 0, i_lim = 0, dq = 0, dq_end = 0;
  for (std::size_t k = 0; k < t.size(); ++k) {
    i_ref = std::max(i_ref, std::abs(ref.i[k]));
    i_lim = std::max(i_lim, std::abs(lim.i[k]));
    dq = std::max(dq, std::abs(lim.q[k] - ref.q[k]));
  }
  dq_end = std::abs(lim.q[static_cast<std::size_t>(3.0 * kRate)] -
                    ref.q[static_cast<std::size_t>(3.0 * kRate)]);
  std::printf(
      "peak |i| nominal %.3g A, limited %.3g A; max |dq| %.3g m, in the hold %.3g m; newton "
      "failures %ld\n",
      i_ref, i_lim, dq, dq_end, lim.newton_failures);
  EXPECT_GT(i_ref, 1.5 * I);
  EXPECT_LE(i_lim, I * (1 + 1e-12));
  EXPECT_GT(i_lim, 0.8 * I);
  EXPECT_GT(dq, 20e-6);     // the stroke lags on the ramps
  EXPECT_LT(dq_end, 1e-7);  // and catches up in the hold
  EXPECT_EQ(lim.newton_failures, 0);
}

TEST(EffectsModel, HysteresisKeepsAnOffsetThroughTheHold) {
  const auto truth = hi::synthetic_truth();
  const auto [t, v] = steps(10.0);
  const auto ref = hd::simulate_augmented<double>(truth, {}, kMass, t, v);
  const auto hy = hd::simulate_augmented<double>(
      truth,
      with(Effect::kHysteresis, {{EffectParamId::kHystF, 0.05}, {EffectParamId::kHystX, 5e-5}}),
      kMass, t, v);
  hd::EffectParams fr = with(Effect::kCoulombFriction, {{EffectParamId::kCoulombF, 0.05}});
  const auto cf = hd::simulate_augmented<double>(truth, fr, kMass, t, v);
  // Late in the first hold (the 5 kV level spans 0.5 .. 3.5 s) and in the second (3 kV). The
  // sign of the offset is set by the last reversal of the (under-damped) settling.
  const std::size_t k1 = static_cast<std::size_t>(3.4 * kRate),
                    k2 = static_cast<std::size_t>(7.4 * kRate);
  std::printf("hold offsets: hysteresis %.3g / %.3g m, friction %.3g / %.3g m\n",
              hy.q[k1] - ref.q[k1], hy.q[k2] - ref.q[k2], cf.q[k1] - ref.q[k1],
              cf.q[k2] - ref.q[k2]);
  EXPECT_GT(std::abs(hy.q[k1] - ref.q[k1]), 5e-6);  // the offset persists through the hold
  EXPECT_GT(std::abs(hy.q[k2] - ref.q[k2]), 5e-6);
  EXPECT_LT(std::abs(cf.q[k1] - ref.q[k1]),
            0.2 * std::abs(hy.q[k1] - ref.q[k1]));  // friction relaxed
  EXPECT_EQ(hy.newton_failures, 0);
}

TEST(EffectsModel, JetGradientsMatchFiniteDifferences) {
  const auto truth = hi::synthetic_truth();
  const auto [t, v] = steps(2.0);
  using J = ceres::Jet<double, 3>;
  const double I = 4e-5, F = 0.05, X = 5e-5;
  hd::EffectParamsT<J> e;
  e.enable(Effect::kAmplifierCurrentLimit);
  e.enable(Effect::kHysteresis);
  e[EffectParamId::kIMax] = J(I, 0);
  e[EffectParamId::kHystF] = J(F, 1);
  e[EffectParamId::kHystX] = J(X, 2);
  const auto tj = hd::simulate_augmented<J>(truth.cast<J>(), e, kMass, t, v);
  auto f = [&](double i, double fh, double xh) {
    hd::EffectParams d = with(Effect::kAmplifierCurrentLimit, {{EffectParamId::kIMax, i}});
    d.enable(Effect::kHysteresis);
    d[EffectParamId::kHystF] = fh;
    d[EffectParamId::kHystX] = xh;
    return hd::simulate_augmented<double>(truth, d, kMass, t, v);
  };
  const double h[3] = {1e-4 * I, 1e-4 * F, 1e-4 * X};
  const auto p0 = f(I + h[0], F, X), m0 = f(I - h[0], F, X);
  const auto p1 = f(I, F + h[1], X), m1 = f(I, F - h[1], X);
  const auto p2 = f(I, F, X + h[2]), m2 = f(I, F, X - h[2]);
  const hd::AugTrajectory<double>* P[3] = {&p0, &p1, &p2};
  const hd::AugTrajectory<double>* M[3] = {&m0, &m1, &m2};
  for (int c = 0; c < 3; ++c) {
    double worst_q = 0, scale_q = 0, worst_i = 0, scale_i = 0;
    for (std::size_t k = 0; k < t.size(); ++k) {
      const double fq = (P[c]->q[k] - M[c]->q[k]) / (2 * h[c]);
      const double fi = (P[c]->i[k] - M[c]->i[k]) / (2 * h[c]);
      worst_q = std::max(worst_q, std::abs(tj.q[k].v[c] - fq));
      worst_i = std::max(worst_i, std::abs(tj.i[k].v[c] - fi));
      scale_q = std::max(scale_q, std::abs(fq));
      scale_i = std::max(scale_i, std::abs(fi));
    }
    std::printf("parameter %d: dq scale %.3g err %.3g; di scale %.3g err %.3g\n", c, scale_q,
                worst_q, scale_i, worst_i);
    EXPECT_GT(scale_q, 0.0);
    EXPECT_LT(worst_q, 1e-3 * scale_q) << c;
    EXPECT_LT(worst_i, 1e-3 * scale_i) << c;
  }
}

// The model file's effects run by the CVODE simulator (full electrical port, hasel simulate and
// the plant simulator) agree with the discrepancy library's quasi-static augmented simulation
// (which the effects were identified with) on the suite's step record: 50 ms ramps are slow
// for the r C of microseconds, and both integrate the same mechanics.
TEST(EffectsModel, CvodeSimulatorAgreesWithTheAugmentedSimulation) {
  using E = EffectParamId;
  const auto truth = hi::synthetic_truth();
  const auto [t, v] = steps(6.0);
  const hasel::sim::PiecewiseLinear input(t, v);
  struct Case {
    const char* name;
    hd::EffectParams e;
  };
  hd::EffectParams two = with(Effect::kHysteresis, {{E::kHystF, 0.05}, {E::kHystX, 5e-5}});
  two.enable(Effect::kLeakage);
  two[E::kLeakG] = 4e-9;
  const std::vector<Case> cases{
      {"nominal", {}},
      {"load_mass_error", with(Effect::kLoadMassError, {{E::kMassScale, 1.2}})},
      {"sensor_delay", with(Effect::kSensorDelay, {{E::kDelay, 0.004}})},
      {"leakage", with(Effect::kLeakage, {{E::kLeakG, 4e-9}})},
      {"charge_retention",
       with(Effect::kChargeRetention, {{E::kRetKappa, 0.3}, {E::kRetTau, 1.0}})},
      {"zipping_threshold", with(Effect::kZippingThreshold, {{E::kVOn, 1200}})},
      {"viscoelastic_creep",
       with(Effect::kViscoelasticCreep, {{E::kCreepK, 200}, {E::kCreepTau, 1.0}})},
      {"coulomb_friction", with(Effect::kCoulombFriction, {{E::kCoulombF, 0.1}})},
      {"amplifier_current_limit", with(Effect::kAmplifierCurrentLimit, {{E::kIMax, 4e-5}})},
      {"hysteresis", with(Effect::kHysteresis, {{E::kHystF, 0.05}, {E::kHystX, 5e-5}})},
      {"hysteresis + leakage", two},
  };
  hd::AugOptions fine;
  fine.substeps = 8;
  for (const auto& c : cases) {
    const auto aug = hd::simulate_augmented<double>(truth, c.e, kMass, t, v, fine);
    const auto pts = hasel::sim::simulate(truth, c.e, kMass, input, t.back(), kRate);
    ASSERT_EQ(pts.size(), t.size()) << c.name;
    double dq = 0, di = 0, q_range = 0, effect = 0;
    const auto nom = hd::simulate_augmented<double>(truth, {}, kMass, t, v, fine);
    for (std::size_t k = 0; k < t.size(); ++k) {
      dq = std::max(dq, std::abs(pts[k].q_meas_m - aug.q[k]));
      di = std::max(di, std::abs(pts[k].i_A - aug.i[k]));
      q_range = std::max(q_range, aug.q[k]);
      effect = std::max(effect, std::abs(aug.q[k] - nom.q[k]));
    }
    std::printf(
        "%-24s CVODE vs quasi-static: max |dq| %.3g m (effect on q %.3g m, stroke %.3g m), max "
        "|di| %.3g A\n",
        c.name, dq, effect, q_range, di);
    EXPECT_LT(dq, 0.5e-6) << c.name;  // half the laser noise of the suite
    EXPECT_LT(di, 1e-6) << c.name;    // half its current noise
  }
}
