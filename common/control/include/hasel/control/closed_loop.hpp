// In-process closed loop (no DDS): simulator (plant) -> sensor model -> controller node
// (estimators + IDA-PBC) -> amplifier model -> simulator, at a fixed control period with sample
// and hold. Produces the experiment CSV (with q_ref_m, v_cmd_V, ... columns) and the metrics.
#pragma once

#include <string>
#include <vector>

#include "hasel/control/metrics.hpp"
#include "hasel/control/nodes.hpp"
#include "hasel/io/experiment_csv.hpp"
#include "hasel/model/effects.hpp"
#include "hasel/model/model_file.hpp"
#include "hasel/sim/input_signal.hpp"
#include "hasel/sim/simulator.hpp"

namespace hasel::control {

/// Trek-610E-like high-voltage amplifier: output = gain x input, clamped to [v_min, v_max], and
/// the output current limited to i_max. Driving a capacitive load C, a current limit is a slew
/// limit dV/dt <= i_max / C: the output ramps from its present value to the target at that
/// rate, then holds. The ramp is handed to the simulator as a piecewise-linear input, so the
/// stiff electrical port sees a bounded current instead of a voltage jump.
struct AmplifierConfig {
  double gain_V_per_V = 1000.0;
  double v_min_V = 0.0, v_max_V = 10000.0;
  double i_max_A = 2e-3;
};

class AmplifierModel {
 public:
  explicit AmplifierModel(AmplifierConfig cfg) : cfg_(cfg) {}
  /// Output over [t, t + T] for a command issued at t, load capacitance C: a ramp then a hold.
  sim::PiecewiseLinear drive(double t_s, double period_s, double command_V, double C_F);
  double output() const { return v_out_; }
  void reset(double v = 0) { v_out_ = v; }
  const AmplifierConfig& config() const { return cfg_; }

 private:
  AmplifierConfig cfg_;
  double v_out_ = 0;
};

/// The plant: the "true" rig (may differ from the controller's model).
struct PlantConfig {
  model::ModelParams params = model::default_rig_params();  ///< nominal (before scaling)
  model::EffectParams effects;  ///< model extensions (the model file's `effects`)
  double load_mass_kg = 0.2;
  double mass_scale = 1.0;                    ///< plant mass = load_mass x scale (robustness runs)
  double stiffness_scale = 1.0;               ///< spring theta0, theta1 (both springs) x scale
  std::vector<sim::LoadChange> load_changes;  ///< absolute masses at times (before scaling)
  double rtol = 1e-6;
};

struct ClosedLoopConfig {
  std::string name = "closed_loop";
  double period_s = 1e-3;
  double duration_s = 0;  ///< 0: the reference's duration
  double start_m = 0;
  Trajectory reference;
  PlantConfig plant;
  SensorConfig sensors;
  AmplifierConfig amplifier;
  ControllerConfig controller;
  model::ModelParams controller_model = model::default_rig_params();  ///< its own model
  EstimatorConfig estimator;
  MetricsConfig metrics;
};

struct ClosedLoopRow {
  /// i_A: mean terminal current over (t_{k-1}, t_k] (0 in the first row); i_inst_A: at t_k.
  double t_s, v_V, q_m, i_A, i_inst_A, p_kgmps, Q_C;
  double q_ref_m, dq_ref_mps, q_meas_m, q_est_m, p_est_kgmps, Q_est_C, v_cmd_V, v_mon_V, i_meas_A;
  double u_i_V, x_c_C, Q_star_C, load_mass_kg;
};

struct ClosedLoopResult {
  std::vector<ClosedLoopRow> rows;
  Metrics metrics;
  bool failed = false;  ///< the simulation threw (reported in `error`)
  std::string error;
  long sim_steps = 0;
};

/// Applies plant scaling (mass and stiffness) to the nominal parameters.
model::ModelParams scaled_plant_params(const PlantConfig& p);

/// Memory a run's rows may take: run_closed_loop refuses a longer run (std::length_error with
/// the figure) before allocating; a non-finite or negative duration is std::invalid_argument.
inline constexpr double kMaxClosedLoopBytes = 4e9;

ClosedLoopResult run_closed_loop(const ClosedLoopConfig& cfg);

io::Experiment to_experiment(const ClosedLoopResult& r, const ClosedLoopConfig& cfg);

}  // namespace hasel::control
