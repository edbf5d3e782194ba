// Controller node (no DDS): Reference (latched) + Measurement (trigger) -> VoltageCommand and
// ControllerStatus, with control::IdaPbcController (paper eq. 23 + integral action).
//
// The state estimator lives in sensor_acquisition (Measurement carries q_est, p_est, Q_est):
// the controller only applies the control law, as control::ControllerNode does after its
// estimators. A feedforward lead is served by extrapolating the latest reference
// (q + dq L + ddq L^2 / 2), since the reference arrives as samples, not as a function.
#pragma once

#include <cstdint>
#include <optional>

#include "hasel/control/controller.hpp"
#include "hasel/model/model_file.hpp"
#include "hasel/dds/topics.hpp"

namespace hasel::services {

struct ControllerServiceConfig {
  uint32_t actuator_id = 0;
  model::ModelParams model = model::default_rig_params();
  control::ControllerConfig controller;
};

class ControllerServiceNode {
 public:
  explicit ControllerServiceNode(const ControllerServiceConfig& cfg);

  void on_reference(const msg::Reference& r) { ref_ = r; }
  bool has_reference() const { return ref_.has_value(); }
  const std::optional<msg::Reference>& reference() const { return ref_; }

  struct Output {
    msg::VoltageCommand command;
    msg::ControllerStatus status;
  };
  /// Trigger. Without any reference yet: HOLD at 0 V. Non-finite estimates: FAULT (the law's
  /// safe fallback). Latency fields of the status are left to the service.
  Output step(const msg::Measurement& m);

  const control::IdaPbcController& law() const { return ctl_; }

 private:
  ControllerServiceConfig cfg_;
  control::IdaPbcController ctl_;
  std::optional<msg::Reference> ref_;
  bool started_ = false;
  int64_t t0_ns_ = 0;
  uint64_t seq_ = 0;
};

}  // namespace hasel::services
