// Reads a "calibration" object (shared by sensor_acquisition, which applies it, and the plant
// simulator, which uses it as the sensors' true scale factors unless it has its own), and the
// model the controller and the estimator believe (controller, sensor_acquisition).
#pragma once

#include "hasel/model/hasel_model.hpp"
#include "hasel/model/model_file.hpp"
#include "hasel/service/calibration.hpp"
#include "hasel/service/config.hpp"

namespace hasel::service {

inline Calibration parse_calibration(const Config& s) {
  s.allow_only({"laser_m_per_V", "laser_offset_V", "current_A_per_V", "current_offset_V",
                "voltage_V_per_V", "voltage_offset_V"});
  Calibration c;
  c.laser_m_per_V = s.number("laser_m_per_V", c.laser_m_per_V, 1e-9, 1.0);
  c.laser_offset_V = s.number("laser_offset_V", c.laser_offset_V, -10, 10);
  c.current_A_per_V = s.number("current_A_per_V", c.current_A_per_V, 1e-12, 1.0);
  c.current_offset_V = s.number("current_offset_V", c.current_offset_V, -10, 10);
  c.voltage_V_per_V = s.number("voltage_V_per_V", c.voltage_V_per_V, 1e-3, 1e6);
  c.voltage_offset_V = s.number("voltage_offset_V", c.voltage_offset_V, -10, 10);
  return c;
}

/// The model the controller and estimator believe: root "model" file, or the default rig.
inline model::ModelParams controller_model(const Config& root) {
  if (root.has("model")) return model::load_model_file(root.path("model")).params;
  return model::default_rig_params();
}

}  // namespace hasel::service
