// Model files: JSON with the paper's symbols and the unit in each key name.
//
//   {
//     "schema": "hasel-model/1",
//     "description": "...",
//     "geometry":   {"kind": "diamond" | "arc" (optional, default "diamond"; geometry.hpp),
//                    "L_p_m":..., "L_e_m":..., "w_m":..., "t_m":..., "A_m2":..., "n_pouches":...},
//     "electrical": {"eps_r":..., "eps_0_F_per_m":..., "r_ohm":...},
//     "environment":{"g_m_per_s2":...},                                       (optional)
//     "springs": {"v": {"phi1_m_per_kg":..., "phi0_m":..., "theta1_N_per_m2":...,
//                       "theta0_N_per_m":..., "lambda1_Ns_per_m2":..., "lambda0_Ns_per_m":...},
//                 "h": {...same keys...}},
//     "effects": [...]                          (optional; extensions, see common/discrepancy)
//   }
//
// Loading validates everything and throws ModelFileError naming the file and the key.
#pragma once

#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>

#include "hasel/model/params.hpp"

namespace hasel::model {

class ModelFileError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// A loaded model file: the parameters plus whatever else the file carries (effects).
struct ModelFile {
  ModelParams params;
  std::string description;
  nlohmann::json effects = nlohmann::json::array();  ///< extensions, kept verbatim
  std::string source;                                ///< path it was loaded from
};

/// Parses and validates; `source` names the file in error messages.
ModelFile parse_model(const nlohmann::json& j, const std::string& source);
/// Reads, parses and validates a model file.
ModelFile load_model_file(const std::string& path);
/// Serialises (round-trips through parse_model).
nlohmann::json to_json(const ModelFile& m);
void save_model_file(const ModelFile& m, const std::string& path);

/// Stacks of more pouches than this are refused as absurd (the rig has 10).
inline constexpr double kMaxPouches = 1000;

/// Checks physical admissibility of parameters; throws ModelFileError("<source>: <key>: ...").
void validate(const ModelParams& p, const std::string& source);

/// The project's default rig (deploy/models/default_rig.json holds the same values).
ModelParams default_rig_params();

}  // namespace hasel::model
