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
      {Effect::kLoadMassError,
       "the same voltage steps with two different known loads (a mass error scales every static "
       "stroke like a load change)"},
      {Effect::kSensorDelay,
       "a fast chirp or a 10-20 Hz sine (a delay grows the phase lag linearly with frequency, "
       "without changing the amplitude)"},
      {Effect::kLeakage,
       "a long DC hold with the current monitor recorded (leakage: constant current G V, no stroke "
       "drift)"},
      {Effect::kChargeRetention,
       "a long DC hold then V -> 0 with the current recorded (retention: decaying current and a "
       "residual stroke after V -> 0)"},
      {Effect::kZippingThreshold,
       "a slow voltage ramp from 0 to 20 % of full scale (threshold: no stroke until V_on, then "
       "the nominal curve shifted)"},
      {Effect::kViscoelasticCreep,
       "long holds at several voltages and a step down to a lower non-zero level (creep: "
       "exponential approach with the same tau, no current signature)"},
      {Effect::kCoulombFriction,
       "a very slow triangle wave (friction: stick-slip and a stroke-vs-voltage loop whose width "
       "does not shrink with frequency)"},
      {Effect::kAmplifierCurrentLimit,
       "fast voltage steps and ramps of several slopes with the command as v_V and the current "
       "recorded (a current limit clips |i| at I_max and delays the stroke only while it clips; "
       "slow signals show nothing)"},
      {Effect::kHysteresis,
       "a slow triangle wave with a partial reversal, then long holds (hysteresis: a "
       "rate-independent loop and offsets that persist in holds, where smoothed friction and creep "
       "relax)"},
      {Effect::kSensorBaselineDrift,
       "a long record at 0 V (and one long hold) with the position sensor on (a baseline drift "
       "moves the reading with no voltage and no current)"},
      {Effect::kCurrentOffset,
       "DC holds at two or more voltage levels with the current recorded (an offset is the same at "
       "every level; leakage grows with V)"},
      {Effect::kDielectricAbsorption,
       "a long DC hold then V -> 0 with the current recorded and the stroke watched (absorption: a "
       "current decaying with two time constants after each step, no stroke drift; retention "
       "drifts the stroke too)"},
  };
  return k;
}
/// Name and bounds from the model's table (hasel/model/effects.hpp), fitting data from here.
EffectParamInfo param(EffectParamId id, double scale, std::vector<double> starts,
                      double tolerance = 0, bool may_vanish = false, int companion = -1) {
  for (const auto& es : model::effect_specs())
    for (const auto& ps : es.params)
      if (ps.id == id)
        return {id,        ps.key,     ps.lower, ps.upper, scale, std::move(starts),
                tolerance, may_vanish, companion};
  throw std::logic_error("effect parameter without a model spec");
}
}  // namespace

const std::vector<EffectInfo>& catalogue() {
  static const std::vector<EffectInfo> k{
      {Effect::kLoadMassError,
       "load_mass_error",
       "m -> s_m m in H (kinetic and gravity terms) and in the rest lengths xi(m)",
       "static offsets in every hold, proportional to the load's share of the force; transients "
       "slightly slower/faster",
       {param(E::kMassScale, 1.0, {1.0, 1.3}, 0.01)},
       0},
      {Effect::kSensorDelay,
       "sensor_delay",
       "q_meas(t) = q(t - tau_d) (laser / acquisition latency)",
       "residual ~ -tau_d qdot: only in transients, odd in the direction of motion; none in holds",
       {param(E::kDelay, 0.005, {0.002, 0.01})},
       0},
      {Effect::kLeakage,
       "leakage",
       "conductance G across the electrodes: i += G V_c, dissipation G V_c^2 in the electrical "
       "port",
       "current residual proportional to V (also in holds); no stroke signature",
       {param(E::kLeakG, 1e-8, {1e-9})},
       0},
      {Effect::kChargeRetention,
       "charge_retention",
       "second branch in parallel with the electrodes: capacitance kappa C(q) (so it pulls on the "
       "zipping front) in series with r2; "
       "state y = Q2/(kappa C(0)), ydot = (V - y C(0)/C(q))/tau2, tau2 = r2 kappa C(0); force "
       "-kappa V2^2 C'/2; i += kappa C(0) ydot",
       "stroke drifts up during DC holds and a residual stroke decays after V -> 0 (time constant "
       "tau2); decaying current after each step",
       {param(E::kRetKappa, 0.1, {0.1, 0.5}), param(E::kRetTau, 1.0, {0.2, 2.0})},
       1},
      {Effect::kZippingThreshold,
       "zipping_threshold",
       "no electrostatic force below the onset voltage: V_c^2 -> (V_c^2 - V_on^2)^+ (smoothed) in "
       "dH_c/dq",
       "stroke lower than nominal at every non-zero voltage, by the same force V_on^2 C'/2; "
       "nothing at 0 V",
       {param(E::kVOn, 1000.0, {300.0, 1000.0, 2500.0})},
       0},
      {Effect::kViscoelasticCreep,
       "viscoelastic_creep",
       "standard-linear-solid branch on q: spring k_c in series with a dashpot b_c = k_c tau_c, "
       "state x_c; "
       "H += k_c (q - x_c)^2 / 2, x_c dot = (q - x_c)/tau_c",
       "after each step the stroke first overshoots less, then creeps exponentially (tau_c) to the "
       "nominal level; no current signature",
       {param(E::kCreepK, 100.0, {30.0, 300.0, 3000.0}), param(E::kCreepTau, 1.0, {0.2, 2.0})},
       1},
      {Effect::kCoulombFriction,
       "coulomb_friction",
       "friction force F_c tanh(qdot / v_eps) in the momentum equation (dissipative, v_eps = 1 "
       "mm/s fixed)",
       "stroke stops short in every hold (on the side it came from): residual sign follows the "
       "last direction of motion",
       {param(E::kCoulombF, 0.1, {0.01, 0.05, 0.2})},
       0},
      {Effect::kAmplifierCurrentLimit,
       "amplifier_current_limit",
       "the terminal current through the series resistance saturates at I_max: i = u / (1 + "
       "(u/I_max)^4)^(1/4), "
       "u = (V - V_e)/r, with V the command (the data's v_V) and V_e the electrode voltage (a "
       "state: C V_e dot = i - C' qdot V_e - branch currents)",
       "during fast voltage changes |i| clips at I_max (measured current flat where the nominal "
       "one peaks) and the stroke lags while it clips; nothing in holds or slow signals",
       {param(E::kIMax, 1e-4, {1e-5, 3e-5, 1e-4, 3e-4, 1e-3})},
       1},
      {Effect::kHysteresis,
       "hysteresis",
       "Dahl element on the mechanical port: force F_h w opposing the motion, x_h wdot = qdot - "
       "|qdot|_e w (|qdot|_e = sqrt(qdot^2 + v_h^2) - v_h, v_h = 10 um/s fixed); "
       "storage F_h x_h w^2/2, dissipation F_h |qdot|_e w^2",
       "stroke short of nominal on the side it came from, persisting through holds (no "
       "relaxation); a stroke-vs-voltage loop that does not shrink at low frequency; no current "
       "signature",
       {param(E::kHystF, 0.1, {0.02, 0.1, 0.3}), param(E::kHystX, 1e-4, {2e-5, 2e-4})},
       1},
      {Effect::kSensorBaselineDrift,
       "sensor_baseline_drift",
       "the position sensor's baseline drifts: q_meas += r_d s + c_d s^2, s = time since the "
       "record's first sample (each experiment drifts from its own start)",
       "a slowly growing stroke offset in every record, also at 0 V and in rest (where the model "
       "is pinned at q = 0); no current signature",
       {param(E::kDriftRate, 1e-6, {0.0}, 0, true), param(E::kDriftCurv, 1e-7, {0.0}, 0, true)},
       0},
      {Effect::kCurrentOffset,
       "current_offset",
       "the current monitor reads an offset while the amplifier drives: i_meas += I_0 V^2/(V^2 + "
       "V_s^2), V_s = 50 V fixed "
       "(the zero-voltage calibration removes what it reads at 0 V; without quiet samples at 0 V "
       "this is the monitor's whole offset)",
       "a constant current residual at every non-zero voltage, the same at every level (leakage "
       "grows with V); no stroke signature",
       {param(E::kCurrentOffset, 1e-6, {1e-6, -1e-6})},
       0},
      {Effect::kDielectricAbsorption,
       "dielectric_absorption",
       "two Debye branches in the film's bulk across the electrodes, capacitance kappa_k C(0) in "
       "series with r_k (tau_k = r_k kappa_k C(0)), "
       "independent of the zipping: tau_k u_k dot = V - u_k, i += sum_k kappa_k C(0) (V - "
       "u_k)/tau_k; tau_1 in [0.01, 1] s, tau_2 in [1, 300] s "
       "(C(0), the unzipped capacitance, is small: kappa_k of tens to hundreds are the film's "
       "bulk)",
       "after every voltage step a current decaying with two time constants (fast and slow), the "
       "same sign as the step; no stroke signature (charge_retention moves the stroke too)",
       {param(E::kAbsKappa1, 30.0, {30.0}), param(E::kAbsTau1, 0.3, {0.1, 0.5}, 0, false, 0),
        param(E::kAbsKappa2, 30.0, {30.0}, 0, true),
        param(E::kAbsTau2, 10.0, {3.0, 20.0}, 0, false, 2)},
       0},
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

const std::string& probe_experiment(Effect e) {
  return probes().at(static_cast<std::size_t>(e)).probe;
}

std::string discriminating_experiment(Effect a, Effect b) {
  const auto& pa = probes().at(static_cast<std::size_t>(a));
  const auto& pb = probes().at(static_cast<std::size_t>(b));
  return "to tell " + effect_name(a) + " from " + effect_name(b) + ": " + pa.probe + "; or " +
         pb.probe;
}

nlohmann::json effect_to_json(Effect e, const EffectParams& p, const EffectParams* sigma) {
  const auto& info = effect_info(e);
  nlohmann::json j = model::effect_json(e, p);  // type + parameters (the model file's part)
  if (sigma) {
    nlohmann::json se = nlohmann::json::object();
    for (const auto& pi : info.params) se[pi.name] = (*sigma)[pi.id];
    j["std_errors"] = se;
  }
  j["equation"] = info.equation;
  return j;
}

EffectParams effects_from_json(const nlohmann::json& effects) {
  return model::parse_effects(effects, "effects");
}

}  // namespace hasel::discrepancy
