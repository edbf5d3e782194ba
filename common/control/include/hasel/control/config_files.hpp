// Controller files (deploy/controllers/*.json) and scenario files (deploy/scenarios/*.json).
// Keys carry their unit. Loading validates every value and throws ConfigFileError
// "<file>: <key>: <problem>".
//
// Controller file:
//   {"schema": "hasel-controller/1", "name": "...", "description": "...",
//    "nominal_load_mass_kg": 0.2, "period_s": 0.001,
//    "gains": {"kp_N_per_m":..., "alpha1_A_per_N":..., "alpha2_C_per_m":..., "kQ_per_F":...,
//              "Ki_ohm_per_F":...},
//    "integral_action": {"enabled": true, "form": "corrected" | "as_printed"},   (optional)
//    "feedforward": {"enabled": true, "lead_s": 0.001},                          (optional)
//    "limits": {"v_min_V": 0, "v_max_V": 10000},                                 (optional)
//    "estimator": {"momentum": "kalman" | "differentiator", "q_noise_m": 1e-6,
//                  "jerk_psd": ..., "accel_psd": ..., "use_model": true,
//                  "differentiator_Hz": 60,
//                  "charge": "capacitance" | "current_integration",
//                  "charge_correction_Hz": 5}}                                   (optional)
//
// Scenario file:
//   {"schema": "hasel-scenario/1", "name": "...", "description": "...",
//    "start_m": 0, "duration_s": (optional), "control_period_s": 0.001,
//    "reference": [segments, see reference.hpp],
//    "plant": {"load_mass_kg": 0.2, "mass_scale": 1, "stiffness_scale": 1, "rtol": 1e-6,
//              "model_file": (optional, relative to the scenario's folder)},
//    "load_changes": [{"t_s": 3.0, "load_mass_kg": 0.3}],                          (optional)
//    "sensors": {"q_noise_m":..., "q_quant_m":..., "i_noise_A":..., "i_quant_A":...,
//                "i_offset_A":..., "v_noise_V":..., "v_quant_V":..., "seed":...},  (optional)
//    "amplifier": {"gain_V_per_V": 1000, "v_min_V": 0, "v_max_V": 10000, "i_max_A": 0.002},
//    "metrics": {"plateau_settle_s":..., "band":..., "sine_skip_periods":..., ...},
//    "controllers": ["ida_pbc.json", ...]  (relative to deploy/controllers; for the CLI)}
#pragma once

#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <vector>

#include "hasel/control/closed_loop.hpp"

namespace hasel::control {

class ConfigFileError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct ControllerFile {
  ControllerConfig controller;
  EstimatorConfig estimator;
  std::string description;
  std::string source;
};

ControllerFile parse_controller(const nlohmann::json& j, const std::string& source);
ControllerFile load_controller_file(const std::string& path);
nlohmann::json to_json(const ControllerFile& c);
void save_controller_file(const ControllerFile& c, const std::string& path);

struct ScenarioFile {
  ClosedLoopConfig config;  ///< controller part left at defaults
  std::vector<std::string> controllers;
  std::string description;
  std::string source;
};

ScenarioFile parse_scenario(const nlohmann::json& j, const std::string& source,
                            const std::string& base_dir = "");
ScenarioFile load_scenario_file(const std::string& path);

/// A scenario run with a controller: the controller file's settings put into the config.
ClosedLoopConfig with_controller(ClosedLoopConfig cfg, const ControllerFile& c);

}  // namespace hasel::control
