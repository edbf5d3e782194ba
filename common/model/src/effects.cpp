#include "hasel/model/effects.hpp"

#include <stdexcept>

namespace hasel::model {
namespace {
using E = EffectParamId;
}

const std::vector<EffectSpec>& effect_specs() {
  static const std::vector<EffectSpec> k{
      {Effect::kLoadMassError, "load_mass_error", {{E::kMassScale, "mass_scale", 0.3, 3.0}}, 0},
      {Effect::kSensorDelay, "sensor_delay", {{E::kDelay, "tau_d_s", 0.0, 0.05}}, 0},
      {Effect::kLeakage, "leakage", {{E::kLeakG, "G_S", 0.0, 1e-5}}, 0},
      {Effect::kChargeRetention,
       "charge_retention",
       {{E::kRetKappa, "kappa", 0.0, 3.0}, {E::kRetTau, "tau2_s", 0.01, 100.0}},
       1},
      {Effect::kZippingThreshold, "zipping_threshold", {{E::kVOn, "V_on_V", 0.0, 8000.0}}, 0},
      {Effect::kViscoelasticCreep,
       "viscoelastic_creep",
       {{E::kCreepK, "k_c_N_per_m", 0.0, 1e5}, {E::kCreepTau, "tau_c_s", 0.01, 100.0}},
       1},
      {Effect::kCoulombFriction, "coulomb_friction", {{E::kCoulombF, "F_c_N", 0.0, 10.0}}, 0},
      {Effect::kAmplifierCurrentLimit,
       "amplifier_current_limit",
       {{E::kIMax, "I_max_A", 1e-7, 1.0}},
       0},
      {Effect::kHysteresis,
       "hysteresis",
       {{E::kHystF, "F_h_N", 0.0, 10.0}, {E::kHystX, "x_h_m", 1e-6, 1e-2}},
       1},
      {Effect::kSensorBaselineDrift,
       "sensor_baseline_drift",
       {{E::kDriftRate, "r_d_m_per_s", -1e-4, 1e-4}, {E::kDriftCurv, "c_d_m_per_s2", -1e-5, 1e-5}},
       0},
      {Effect::kCurrentOffset, "current_offset", {{E::kCurrentOffset, "I_0_A", -1e-3, 1e-3}}, 0},
      {Effect::kDielectricAbsorption,
       "dielectric_absorption",
       {{E::kAbsKappa1, "kappa_1", 0.0, 2000.0},
        {E::kAbsTau1, "tau_1_s", 0.01, 1.0},
        {E::kAbsKappa2, "kappa_2", 0.0, 2000.0},
        {E::kAbsTau2, "tau_2_s", 1.0, 300.0}},
       0},
  };
  return k;
}

const EffectSpec& effect_spec(Effect e) { return effect_specs().at(static_cast<std::size_t>(e)); }

Effect parse_effect_name(const std::string& name) {
  std::string all;
  for (const auto& c : effect_specs()) {
    if (name == c.name) return c.effect;
    all += std::string(" ") + c.name;
  }
  throw std::invalid_argument("unknown effect '" + name + "'; valid:" + all);
}

EffectParams parse_effects(const nlohmann::json& effects, const std::string& source) {
  EffectParams p;
  if (!effects.is_array()) throw std::invalid_argument(source + ": effects: expected an array");
  for (std::size_t k = 0; k < effects.size(); ++k) {
    const auto& j = effects[k];
    const std::string where = source + ": effects[" + std::to_string(k) + "]";
    if (!j.is_object() || !j.contains("type") || !j["type"].is_string())
      throw std::invalid_argument(where + ": expected an object with a string 'type'");
    Effect e;
    try {
      e = parse_effect_name(j["type"].get<std::string>());
    } catch (const std::invalid_argument& ex) {
      throw std::invalid_argument(where + ": " + ex.what());
    }
    p.enable(e);
    const auto& spec = effect_spec(e);
    if (!spec.params.empty() && (!j.contains("parameters") || !j["parameters"].is_object()))
      throw std::invalid_argument(where + ": missing object 'parameters'");
    for (const auto& ps : spec.params) {
      const auto& par = j["parameters"];
      if (!par.contains(ps.key) || !par[ps.key].is_number())
        throw std::invalid_argument(where + ": " + spec.name + ".parameters." + ps.key +
                                    ": missing or not a number");
      const double x = par[ps.key].get<double>();
      if (!(x >= ps.lower && x <= ps.upper))
        throw std::invalid_argument(where + ": " + spec.name + "." + ps.key + " = " +
                                    std::to_string(x) + " outside its bounds [" +
                                    std::to_string(ps.lower) + ", " + std::to_string(ps.upper) +
                                    "]");
      p[ps.id] = x;
    }
  }
  return p;
}

nlohmann::json effect_json(Effect e, const EffectParams& p) {
  const auto& spec = effect_spec(e);
  nlohmann::json j;
  j["type"] = spec.name;
  nlohmann::json par = nlohmann::json::object();
  for (const auto& ps : spec.params) par[ps.key] = p[ps.id];
  if (e == Effect::kCoulombFriction) par["v_eps_m_per_s"] = kCoulombVelocity;
  if (e == Effect::kHysteresis) par["v_h_m_per_s"] = kHysteresisVelocity;
  if (e == Effect::kCurrentOffset) par["V_s_V"] = kOffsetVoltage;
  j["parameters"] = par;
  return j;
}

}  // namespace hasel::model
