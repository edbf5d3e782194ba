// Sensor acquisition node (no DDS): device-layer AdcFrame -> engineering Measurement.
//
//  1. calibration: q = laser_m_per_V (laser_V - laser_offset_V), i = current_A_per_V (...),
//     v = voltage_V_per_V (...);
//  2. detection, reported in Measurement.flags (never a silent clamp):
//       MEAS_FLAG_DROPOUT   laser volts non-finite or outside [laser_min_V, laser_max_V]
//                           (the laser's out-of-range output);
//       MEAS_FLAG_OUTLIER   |q - last good q| > outlier_jump_m (accepted again after
//                           outlier_accept_after consecutive rejections: a real jump);
//       MEAS_FLAG_SATURATED a monitor at the ADC rail (|V| >= adc_rail_V).
//     On DROPOUT/OUTLIER, q_m carries the raw calibrated value but the estimator is fed the last
//     good q (held);
//  3. the state estimator of the controller (common/control: MomentumKalman or
//     FilteredDifferentiator for p, ChargeEstimator for Q) -> q_est, p_est, Q_est. The Kalman
//     prediction is driven by C(q_est) v_cmd of the previous VoltageCommand (latched input), as
//     in control::ControllerNode; that is why the node also listens to VoltageCommand.
// Trigger: AdcFrame. Latched input: VoltageCommand. Time comes from the frame's sample_time_ns.
#pragma once

#include <cstdint>
#include <optional>

#include "hasel/control/nodes.hpp"
#include "hasel/dds/topics.hpp"
#include "hasel/model/hasel_model.hpp"
#include "hasel/model/model_file.hpp"
#include "hasel/service/calibration.hpp"

namespace hasel::services {

using Calibration = service::Calibration;

struct Detection {
  double laser_min_V = -0.5, laser_max_V = 9.99;  ///< valid laser output
  double adc_rail_V = 9.999;                      ///< |monitor| at/above: saturated
  double outlier_jump_m = 5e-4;                   ///< per sample
  int outlier_accept_after = 5;
};

struct SensorAcquisitionConfig {
  uint32_t actuator_id = 0;
  Calibration calibration;
  Detection detection;
  model::ModelParams model = model::default_rig_params();  ///< the controller's model
  double nominal_mass_kg = 0.2;
  control::EstimatorConfig estimator;
  double start_m = 0.0;
};

class SensorAcquisitionNode {
 public:
  explicit SensorAcquisitionNode(const SensorAcquisitionConfig& cfg);

  /// Latched: the command that will act over the next period (drives the Kalman prediction).
  void on_command(const msg::VoltageCommand& c);
  /// Trigger: one frame -> one measurement.
  msg::Measurement step(const msg::AdcFrame& f);

  uint64_t dropouts() const { return dropouts_; }
  uint64_t outliers() const { return outliers_; }
  uint64_t saturations() const { return saturations_; }
  /// Restarts of the Kalman estimator at the measured stroke after it diverged.
  uint64_t estimator_resets() const { return kf_.resets(); }
  /// sample_time_ns of the last command seen (lockstep ordering check).
  std::optional<int64_t> last_command_time_ns() const { return last_cmd_t_; }

 private:
  SensorAcquisitionConfig cfg_;
  model::HaselModel model_;
  control::MomentumKalman kf_;
  control::FilteredDifferentiator diff_;
  control::ChargeEstimator charge_;
  bool started_ = false;
  int64_t t0_ns_ = 0;
  double q_good_ = 0, q_est_ = 0;
  int outlier_run_ = 0;
  double Q_drive_ = 0;
  uint64_t seq_ = 0, dropouts_ = 0, outliers_ = 0, saturations_ = 0;
  std::optional<int64_t> last_cmd_t_;
};

}  // namespace hasel::services
