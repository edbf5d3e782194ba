#include "hasel/discrepancy/effects.hpp"

#include <stdexcept>

namespace hasel::discrepancy {
namespace {
using E = EffectParamId;

struct Probe {
  Effect e;
  std::string probe;  // the experiment that isolates it
};

const std::vector<Probe>& probes() {
  static const std::vector<Probe> k{
      {Effect::kLoadMassError, "the same voltage steps with two different known loads (a mass error scales every static stroke like a load change)"},
      {Effect::kSensorDelay, "a fast chirp or a 10-20 Hz sine (a delay grows the phase lag linearly with frequency, without changing the amplitude)"},
      {Effect::kLeakage, "a long DC hold with the current monitor recorded (leakage: constant current G V, no stroke drift)"},
      {Effect::kChargeRetention, "a long DC hold then V -> 0 with the current recorded (retention: decaying current and a residual stroke after V -> 0)"},
      {Effect::kZippingThreshold, "a slow voltage ramp from 0 to 20 % of full scale (threshold: no stroke until V_on, then the nominal curve shifted)"},
      {Effect::kViscoelasticCreep, "long holds at several voltages and a step down to a lower non-zero level (creep: exponential approach with the same tau, no current signature)"},
      {Effect::kCoulombFriction, "a very slow triangle wave (friction: stick-slip and a stroke-vs-voltage loop whose width does not shrink with frequency)"},
  };
  return k;
}
}  // namespace

const std::vector<EffectInfo>& catalogue() {
  static const std::vector<EffectInfo> k{
      {Effect::kLoadMassError, "load_mass_error",
       "m -> s_m m in H (kinetic and gravity terms) and in the rest lengths xi(m)",
       "static offsets in every hold, proportional to the load's share of the force; transients slightly slower/faster",
       {{E::kMassScale, "mass_scale", 0.3, 3.0, 1.0, {1.0, 1.3}}}, 0},
      {Effect::kSensorDelay, "sensor_delay", "q_meas(t) = q(t - tau_d) (laser / acquisition latency)",
       "residual ~ -tau_d qdot: only in transients, odd in the direction of motion; none in holds",
       {{E::kDelay, "tau_d_s", 0.0, 0.05, 0.005, {0.002, 0.01}}}, 0},
      {Effect::kLeakage, "leakage",
       "conductance G across the electrodes: i += G V_c, dissipation G V_c^2 in the electrical port",
       "current residual proportional to V (also in holds); no stroke signature",
       {{E::kLeakG, "G_S", 0.0, 1e-5, 1e-8, {1e-9}}}, 0},
      {Effect::kChargeRetention, "charge_retention",
       "second branch in parallel with the electrodes: capacitance kappa C(q) (so it pulls on the zipping front) in series with r2; "
       "state y = Q2/(kappa C(0)), ydot = (V - y C(0)/C(q))/tau2, tau2 = r2 kappa C(0); force -kappa V2^2 C'/2; i += kappa C(0) ydot",
       "stroke drifts up during DC holds and a residual stroke decays after V -> 0 (time constant tau2); decaying current after each step",
       {{E::kRetKappa, "kappa", 0.0, 3.0, 0.1, {0.1, 0.5}}, {E::kRetTau, "tau2_s", 0.01, 100.0, 1.0, {0.2, 2.0}}}, 1},
      {Effect::kZippingThreshold, "zipping_threshold",
       "no electrostatic force below the onset voltage: V_c^2 -> (V_c^2 - V_on^2)^+ (smoothed) in dH_c/dq",
       "stroke lower than nominal at every non-zero voltage, by the same force V_on^2 C'/2; nothing at 0 V",
       {{E::kVOn, "V_on_V", 0.0, 8000.0, 1000.0, {300.0, 1000.0, 2500.0}}}, 0},
      {Effect::kViscoelasticCreep, "viscoelastic_creep",
       "standard-linear-solid branch on q: spring k_c in series with a dashpot b_c = k_c tau_c, state x_c; "
       "H += k_c (q - x_c)^2 / 2, x_c dot = (q - x_c)/tau_c",
       "after each step the stroke first overshoots less, then creeps exponentially (tau_c) to the nominal level; no current signature",
       {{E::kCreepK, "k_c_N_per_m", 0.0, 1e5, 100.0, {30.0, 300.0, 3000.0}},
        {E::kCreepTau, "tau_c_s", 0.01, 100.0, 1.0, {0.2, 2.0}}}, 1},
      {Effect::kCoulombFriction, "coulomb_friction",
       "friction force F_c tanh(qdot / v_eps) in the momentum equation (dissipative, v_eps = 1 mm/s fixed)",
       "stroke stops short in every hold (on the side it came from): residual sign follows the last direction of motion",
       {{E::kCoulombF, "F_c_N", 0.0, 10.0, 0.1, {0.01, 0.05, 0.2}}}, 0},
  };
  return k;
}

const EffectInfo& effect_info(Effect e) { return catalogue().at(static_cast<std::size_t>(e)); }
const std::string& effect_name(Effect e) { return effect_info(e).name; }

Effect parse_effect(const std::string& name) {
  std::string all;
  for (const auto& c : catalogue()) {
    if (c.name == name) return c.effect;
    all += " " + c.name;
  }
  throw std::invalid_argument("unknown effect '" + name + "'; valid:" + all);
}

std::string discriminating_experiment(Effect a, Effect b) {
  const auto& pa = probes().at(static_cast<std::size_t>(a));
  const auto& pb = probes().at(static_cast<std::size_t>(b));
  return "to tell " + effect_name(a) + " from " + effect_name(b) + ": " + pa.probe + "; or " +
         pb.probe;
}

nlohmann::json effect_to_json(Effect e, const EffectParams& p, const EffectParams* sigma) {
  const auto& info = effect_info(e);
  nlohmann::json j;
  j["type"] = info.name;
  nlohmann::json par = nlohmann::json::object(), se = nlohmann::json::object();
  for (const auto& pi : info.params) {
    par[pi.name] = p[pi.id];
    if (sigma) se[pi.name] = (*sigma)[pi.id];
  }
  if (e == Effect::kCoulombFriction) par["v_eps_m_per_s"] = kCoulombVelocity;
  j["parameters"] = par;
  if (sigma) j["std_errors"] = se;
  j["equation"] = info.equation;
  return j;
}

EffectParams effects_from_json(const nlohmann::json& effects) {
  EffectParams p;
  if (!effects.is_array()) throw std::invalid_argument("effects: expected an array");
  for (const auto& j : effects) {
    const Effect e = parse_effect(j.at("type").get<std::string>());
    p.enable(e);
    for (const auto& pi : effect_info(e).params) {
      const double x = j.at("parameters").at(pi.name).get<double>();
      if (!(x >= pi.lower && x <= pi.upper))
        throw std::invalid_argument("effects: " + effect_name(e) + "." + pi.name + " = " +
                                    std::to_string(x) + " outside its bounds");
      p[pi.id] = x;
    }
  }
  return p;
}

}  // namespace hasel::discrepancy
