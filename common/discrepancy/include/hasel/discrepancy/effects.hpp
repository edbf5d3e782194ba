// Catalogue of port-Hamiltonian-consistent discrepancy effects (see common/discrepancy/README.md).
//
// Every effect is a set of extra parameters (all zero / neutral = the nominal model) and, for
// some, one extra energy state. They compose: EffectParamsT holds every effect's parameters at
// once, so a model with two named effects is simulated by the same code (augmented.hpp).
#pragma once

#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace hasel::discrepancy {

/// The effects of the catalogue that are implemented.
enum class Effect : int {
  kLoadMassError = 0,  ///< m -> s_m m
  kSensorDelay,        ///< q measured = q(t - tau)
  kLeakage,            ///< conductance G across the electrodes
  kChargeRetention,    ///< second RC branch (kappa C(q), r2) coupled to the zipping force
  kZippingThreshold,   ///< no electrostatic force below V_on
  kViscoelasticCreep,  ///< standard-linear-solid branch (k_c, tau_c), one internal state
  kCoulombFriction,    ///< smoothed Coulomb friction F_c tanh(qdot / v_eps)
};
constexpr int kNumEffects = 7;

/// Effect parameters (one slot each; EffectParamId indexes them).
enum class EffectParamId : int {
  kMassScale = 0,   ///< s_m [-]
  kDelay,           ///< tau_d [s]
  kLeakG,           ///< G [S]
  kRetKappa,        ///< kappa = C2 / C(q) [-]
  kRetTau,          ///< tau_2 = r2 kappa C(0) [s]
  kVOn,             ///< V_on [V]
  kCreepK,          ///< k_c [N/m]
  kCreepTau,        ///< tau_c = b_c / k_c [s]
  kCoulombF,        ///< F_c [N]
};
constexpr int kNumEffectParams = 9;

/// All effect parameters; the neutral values give the nominal model exactly.
template <typename T>
struct EffectParamsT {
  T v[kNumEffectParams] = {T(1), T(0), T(0), T(0), T(1), T(0), T(0), T(1), T(0)};
  T& operator[](EffectParamId id) { return v[static_cast<int>(id)]; }
  const T& operator[](EffectParamId id) const { return v[static_cast<int>(id)]; }
  /// Which effects are switched on (decides whether their parameters enter the dynamics).
  unsigned active = 0;
  bool on(Effect e) const { return (active >> static_cast<int>(e)) & 1u; }
  void enable(Effect e) { active |= 1u << static_cast<int>(e); }

  template <typename U, typename F>
  EffectParamsT<U> map(F f) const {
    EffectParamsT<U> o;
    for (int k = 0; k < kNumEffectParams; ++k) o.v[k] = f(v[k]);
    o.active = active;
    return o;
  }
};
using EffectParams = EffectParamsT<double>;

/// Smoothing velocity of the Coulomb friction [m/s] (fixed, not identified).
constexpr double kCoulombVelocity = 1e-3;

struct EffectParamInfo {
  EffectParamId id;
  std::string name;   ///< key in the model file, with unit
  double lower, upper;
  double scale;       ///< typical size (optimiser scaling)
  std::vector<double> starts;  ///< multi-start values
};

struct EffectInfo {
  Effect effect;
  std::string name;          ///< "load_mass_error", ...
  std::string equation;      ///< what it adds to eq. (14)
  std::string signature;     ///< where its residual shows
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

/// Model-file representation: {"type": name, "parameters": {key: value}, "std_errors": {...}}.
nlohmann::json effect_to_json(Effect e, const EffectParams& p, const EffectParams* sigma = nullptr);
/// Reads every recognised entry of a model file's `effects` array into p (unknown types throw).
EffectParams effects_from_json(const nlohmann::json& effects);

}  // namespace hasel::discrepancy
