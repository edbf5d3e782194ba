// State estimation for the controller: the rig measures q (laser), the terminal current i
// (amplifier current monitor, averaged over the sample period) and the output voltage
// v_monitor. IDA-PBC (23) needs q, p and Q.
//
// Momentum: p = m v with v from
//  - MomentumKalman: a Kalman filter on the controller's model. State (q, v, d): q' = v,
//    v' = a_model(q, v, Q) + d, d' = white noise, where a_model = (-dH/dq - b v)/m from (13)-(14)
//    and d absorbs what the model gets wrong (load mass, stiffness, the IA's disturbance). The
//    covariance is propagated with the kinematic Jacobian (model stiffness and damping are small
//    against the filter bandwidth), so the gains reach a steady state; the prediction itself uses
//    the full nonlinear model. Without a model (use_model = false) it is a constant-acceleration
//    filter.
//  - FilteredDifferentiator: v = s/(1 + 2 zeta s/w + s^2/w^2) q, discretised (Tustin). The simple
//    baseline.
// Charge:
//  - kCapacitance: Q = C(q) v_monitor (the electrical port settles in r C ~ 4 us, so at the
//    sample instant Q/C = V up to the motional current).
//  - kCurrentIntegration: Q += i T, with drift correction towards C(q) v_monitor at a slow rate
//    (a complementary filter: the integral is trusted at high frequency, the algebraic value at
//    low frequency, so a current-monitor offset cannot make Q drift away).
// All of them take time differences from the samples given (never from a clock).
#pragma once

#include <array>
#include <cstdint>

#include "hasel/model/hasel_model.hpp"

namespace hasel::control {

struct KalmanConfig {
  double q_noise_m = 1e-6;  ///< laser noise standard deviation (measurement R)
  double jerk_psd = 4e2;    ///< process noise on d (white, PSD)  [(m/s^3)^2 / Hz]
  double accel_psd = 1e-4;  ///< process noise on v              [(m/s^2)^2 / Hz]
  bool use_model = true;
};

class MomentumKalman {
 public:
  /// The longest step of the prediction's midpoint rule; a longer sample period is cut into
  /// equal steps (at 1 kHz: one step).
  static constexpr double kMaxPredictionStep_s = 1e-3;
  /// A predicted stroke this far from the measurement, or a predicted speed above
  /// kDivergedSpeed_mps (HASELs move at well under 1 m/s), resets the filter at the measurement.
  static constexpr double kDivergedInnovation_m = 5e-3;
  static constexpr double kDivergedSpeed_mps = 5.0;
  MomentumKalman(const model::ModelParams& params, double nominal_mass_kg, KalmanConfig cfg);
  /// Starts at rest at q0.
  void reset(double q0_m, double t_s);
  /// Prediction over [t_prev, t] driven by `Q_C`, the charge that acted over that period (the
  /// node passes C(q) V_cmd of its previous command), then the update with the measured q.
  /// Returns false (and keeps the state) on a non-finite input. The prediction is cut into
  /// steps of at most kMaxPredictionStep_s; a diverged filter (see below) is reset.
  bool update(double t_s, double q_meas_m, double Q_C);
  double q() const { return x_[0]; }
  double velocity() const { return x_[1]; }
  double momentum() const { return mass_ * x_[1]; }
  double disturbance_accel() const { return x_[2]; }
  /// How often the filter restarted at the measurement because it had diverged.
  uint64_t resets() const { return resets_; }

 private:
  double model_accel(double q, double v, double Q) const;
  model::HaselModel model_;
  KalmanConfig cfg_;
  double mass_;
  std::array<double, 3> x_{};
  std::array<std::array<double, 3>, 3> P_{};
  double t_ = 0;
  bool started_ = false;
  uint64_t resets_ = 0;
};

class FilteredDifferentiator {
 public:
  FilteredDifferentiator(double bandwidth_Hz, double zeta = 0.8)
      : w_(2 * 3.14159265358979323846 * bandwidth_Hz), zeta_(zeta) {}
  void reset(double q0_m, double t_s);
  bool update(double t_s, double q_meas_m);
  double q() const { return y_; }
  double velocity() const { return v_; }

 private:
  double w_, zeta_;
  double y_ = 0, v_ = 0, t_ = 0;
  bool started_ = false;
};

enum class ChargeMode { kCapacitance, kCurrentIntegration };

class ChargeEstimator {
 public:
  ChargeEstimator(const model::ModelParams& params, ChargeMode mode, double correction_Hz = 5.0);
  void reset(double Q0_C, double t_s);
  /// i_avg: the current monitor averaged over the last period; v_mon the voltage monitor.
  bool update(double t_s, double q_m, double i_avg_A, double v_mon_V);
  double charge() const { return Q_; }

 private:
  model::HaselModel model_;  // only C(q) is used: independent of the load mass
  ChargeMode mode_;
  double correction_Hz_;
  double Q_ = 0, t_ = 0;
  bool started_ = false;
};

}  // namespace hasel::control
