// The scale factors of the rig's three sensor channels (laser, current monitor, voltage
// monitor): sensor_acquisition applies them, the plant simulator uses them as the sensors' true
// factors. Physical value = factor * (volts - offset), SI units.
#pragma once

namespace hasel::service {

struct Calibration {
  double laser_m_per_V = 1e-3, laser_offset_V = 0.0;        ///< 1 mm/V laser
  double current_A_per_V = 2e-4, current_offset_V = 0.0;    ///< 0.2 mA/V current monitor
  double voltage_V_per_V = 1000.0, voltage_offset_V = 0.0;  ///< 1 kV/V voltage monitor
};

}  // namespace hasel::service
