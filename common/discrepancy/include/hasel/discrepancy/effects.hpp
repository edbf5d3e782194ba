// Catalogue of port-Hamiltonian-consistent discrepancy effects (see common/discrepancy/README.md).
//
// Every effect is a set of extra parameters (all zero / neutral = the nominal model) and, for
// some, one extra energy state (retention, creep, hysteresis; the current limit adds the
// electrode voltage as a state of the quasi-static integrator). They compose: EffectParamsT
// holds every effect's parameters at once, so a model with two named effects is simulated by
// the same code (augmented.hpp).
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "hasel/model/effects.hpp"

namespace hasel::discrepancy {

// The effect and parameter identifiers, the parameter struct and the equations live in
// common/model (hasel/model/effects.hpp), shared with the CVODE simulator; this catalogue adds
// what the fitting needs (scales, multi-start values, signatures, probe experiments).
using model::Effect;
using model::EffectParamId;
using model::EffectParams;
template <typename T>
using EffectParamsT = model::EffectParamsT<T>;
using model::kCoulombVelocity;
using model::kHysteresisVelocity;
using model::kNumEffectParams;
using model::kNumEffects;

struct EffectParamInfo {
  EffectParamId id;
  std::string name;  ///< key in the model file, with unit
  double lower, upper;
  double scale;                ///< typical size (optimiser scaling)
  std::vector<double> starts;  ///< multi-start values
  /// Engineering tolerance: a value within this of the nominal (neutral) value is not a
  /// discrepancy a user can act on (0: none; the contribution threshold decides).
  double tolerance = 0;
  /// A shape parameter of the family that may vanish (a second relaxation branch, a drift's
  /// curvature): when its estimate is within the bound rule's sigmas of its neutral value it
  /// is reported as absent (this member of the family) rather than making the effect
  /// undetermined.
  bool may_vanish = false;
  /// Index (within the effect) of the parameter whose vanishing makes this one meaningless
  /// (a branch's time constant when its strength vanishes); -1: none.
  int companion = -1;
};

struct EffectInfo {
  Effect effect;
  std::string name;       ///< "load_mass_error", ...
  std::string equation;   ///< what it adds to eq. (14)
  std::string signature;  ///< where its residual shows
  std::vector<EffectParamInfo> params;
  int extra_states = 0;
};

const std::vector<EffectInfo>& catalogue();
const EffectInfo& effect_info(Effect e);
/// Throws std::invalid_argument listing the valid names.
Effect parse_effect(const std::string& name);
const std::string& effect_name(Effect e);

/// The experiment that separates two effects (text for the "ambiguous" verdict).
std::string discriminating_experiment(Effect a, Effect b);
/// The experiment that isolates one effect.
const std::string& probe_experiment(Effect e);

/// Model-file representation: {"type": name, "parameters": {key: value}, "std_errors": {...}}.
nlohmann::json effect_to_json(Effect e, const EffectParams& p, const EffectParams* sigma = nullptr);
/// Reads every entry of a model file's `effects` array (model::parse_effects: unknown types,
/// missing parameters and values outside the bounds throw std::invalid_argument).
EffectParams effects_from_json(const nlohmann::json& effects);

}  // namespace hasel::discrepancy
