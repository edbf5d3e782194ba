// Node-style building blocks: one sample in, one command out per period, time passed in.
// A later "sensor_acquisition service" wraps SensorAcquisition (it will read real monitors
// instead of the simulator's truth) and a "controller service" wraps ControllerNode; the
// in-process runner (closed_loop.hpp) couples the same classes to the simulator.
#pragma once

#include <memory>
#include <random>
#include <string>

#include "hasel/control/controller.hpp"
#include "hasel/control/estimator.hpp"
#include "hasel/control/reference.hpp"

namespace hasel::control {

/// What the rig's acquisition delivers once per period.
struct SensorSample {
  double t_s = 0;
  double q_m = 0;          ///< laser
  double i_A = 0;          ///< current monitor, averaged over the last period
  double v_monitor_V = 0;  ///< output-voltage monitor (in output volts)
};

/// Sensor model: additive Gaussian noise, then quantisation (0 = none), plus a constant offset.
struct SensorConfig {
  double q_noise_m = 1e-6, q_quant_m = 0.0;
  double i_noise_A = 2e-6, i_quant_A = 0.0, i_offset_A = 0.0;
  double v_noise_V = 2.0, v_quant_V = 0.0;
  unsigned seed = 1;
};

/// The physical quantities a sensor looks at (from the simulator, or the real rig).
struct SensorTruth {
  double t_s = 0;
  double q_m = 0;
  double i_avg_A = 0;
  double v_out_V = 0;
};

class SensorAcquisition {
 public:
  explicit SensorAcquisition(SensorConfig cfg) : cfg_(cfg), rng_(cfg.seed) {}
  SensorSample acquire(const SensorTruth& truth);
  const SensorConfig& config() const { return cfg_; }

 private:
  double measure(double x, double sigma, double quant);
  SensorConfig cfg_;
  std::mt19937_64 rng_;
  std::normal_distribution<double> n01_{0.0, 1.0};
};

enum class MomentumMode { kKalman, kDifferentiator };

struct EstimatorConfig {
  MomentumMode momentum = MomentumMode::kKalman;
  KalmanConfig kalman;
  double differentiator_Hz = 60.0;
  ChargeMode charge = ChargeMode::kCapacitance;
  double charge_correction_Hz = 5.0;
};

/// One period of the controller node's work.
struct Command {
  double t_s = 0;
  double v_cmd_V = 0;  ///< output voltage to hold (amplifier output volts)
  double dac_V = 0;    ///< amplifier input = v_cmd / gain
  double q_est_m = 0, p_est_kgmps = 0, Q_est_C = 0;
  RefSample ref;
  ControlOutput ctl;
};

class ControllerNode {
 public:
  ControllerNode(const model::ModelParams& params, ControllerConfig ctl, EstimatorConfig est,
                 Trajectory reference, double amplifier_gain = 1000.0);
  void reset(double t0_s, double q0_m);
  Command step(const SensorSample& s);
  const IdaPbcController& controller() const { return ctl_; }
  const Trajectory& reference() const { return ref_; }

 private:
  IdaPbcController ctl_;
  EstimatorConfig est_cfg_;
  MomentumKalman kf_;
  FilteredDifferentiator diff_;
  ChargeEstimator charge_;
  Trajectory ref_;
  double gain_;
  double Q_drive_ = 0;  // C(q) V_cmd of the last command: what drives the next prediction
};

}  // namespace hasel::control
