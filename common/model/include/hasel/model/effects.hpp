// Model extensions ("effects"): the physics of every entry of the discrepancy catalogue
// (common/discrepancy/README.md), templated on the scalar. One definition shared by the CVODE
// simulator (common/sim, full electrical port) and the quasi-static fitting integrator
// (common/discrepancy/augmented.hpp); no Ceres, no DDS.
//
// Every effect is port-Hamiltonian consistent: an added storage, an added dissipation (R >= 0)
// or a changed constitutive law; none injects energy. With V_n the voltage of the electrode node
// (Q/C in the full model; the applied V, or the limited electrode voltage, in the quasi-static
// one), q the stroke and qdot its rate:
//   load_mass_error      m -> s_m m (kinetic, gravity and xi_j(m) of eq. 33)
//   sensor_delay         q_meas(t) = q(t - tau_d)                         (output only)
//   leakage              i_n += G V_n                         dissipation G V_n^2
//   charge_retention     branch kappa C(q) in series with r2 across the electrodes:
//                        y = Q2/(kappa C(0)), V2 = y C(0)/C(q), ydot = (V_n - V2)/tau2,
//                        tau2 = r2 kappa C(0); i_n += kappa C(0) ydot; dH/dq += -kappa V2^2 C'/2
//                        storage Q2^2/(2 kappa C(q)), dissipation r2 i2^2 = tau2 kappa C(0) ydot^2
//   zipping_threshold    V_n^2 -> S(V_n^2) = smoothed (V_n^2 - V_on^2)^+ in dH_c/dq
//   viscoelastic_creep   dH/dq += k_c (q - x_c), x_c dot = (q - x_c)/tau_c
//                        storage k_c (q - x_c)^2/2, dissipation k_c tau_c x_c dot^2
//   coulomb_friction     pdot -= F_c tanh(qdot / v_eps)           dissipation F_c tanh() qdot
//   amplifier_current_limit  the terminal current through the series resistance saturates:
//                        i = sat(u) = u / (1 + (u/I_max)^4)^(1/4), u = (V - V_n)/r
//                        (V is the command / monitor voltage of the data; dissipation
//                        (V - V_n) i >= 0 in the series element)
//   hysteresis           Dahl element on the mechanical port: normalised spring force
//                        w in (-1, 1), force F_h w (dH/dq += F_h w),
//                        x_h wdot = qdot - |qdot|_e w,  |qdot|_e = sqrt(qdot^2 + v_h^2) - v_h,
//                        storage F_h x_h w^2/2 (the pre-sliding spring k_h = F_h/x_h),
//                        dissipation F_h |qdot|_e w^2 (rate-independent for |qdot| >> v_h)
// Output effects (what the instruments add; no energy, no state of the actuator), with s = t - t_0
// the time since the record's first sample:
//   sensor_baseline_drift  q_meas += r_d s + c_d s^2                    (position sensor)
//   current_offset       i_meas += I_0 V^2 / (V^2 + V_s^2), V_s = 50 V fixed (current monitor
//                        offset while the amplifier drives; the zero-voltage calibration does
//                        not see it)
//   dielectric_absorption  two Debye branches in the film's bulk, capacitance kappa_k C(0) in
//                        series with r_k across the electrodes, independent of the zipping (no
//                        force on the front, unlike charge_retention): tau_k u_k dot = V - u_k,
//                        i_meas += sum_k kappa_k C(0) (V - u_k) / tau_k (tau_1 <= 1 s <= tau_2);
//                        storage kappa_k C(0) u_k^2 / 2, dissipation kappa_k C(0) (V - u_k)^2 /
//                        tau_k
#pragma once

#include <cmath>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

namespace hasel::model {

/// The effects of the catalogue (the order is the index of the tables below).
enum class Effect : int {
  kLoadMassError = 0,      ///< m -> s_m m
  kSensorDelay,            ///< q measured = q(t - tau)
  kLeakage,                ///< conductance G across the electrodes
  kChargeRetention,        ///< second RC branch (kappa C(q), r2) coupled to the zipping force
  kZippingThreshold,       ///< no electrostatic force below V_on
  kViscoelasticCreep,      ///< standard-linear-solid branch (k_c, tau_c), one internal state
  kCoulombFriction,        ///< smoothed Coulomb friction F_c tanh(qdot / v_eps)
  kAmplifierCurrentLimit,  ///< amplifier output current saturates at I_max
  kHysteresis,             ///< Dahl element (F_h, x_h), one internal state
  kSensorBaselineDrift,    ///< q measured += r_d s + c_d s^2 (s: time since the record's start)
  kCurrentOffset,          ///< i measured += I_0 V^2 / (V^2 + V_s^2)
  kDielectricAbsorption,   ///< two bulk Debye branches (kappa_k C(0), tau_k): current only
};
constexpr int kNumEffects = 12;

/// Effect parameters (one slot each).
enum class EffectParamId : int {
  kMassScale = 0,  ///< s_m [-]
  kDelay,          ///< tau_d [s]
  kLeakG,          ///< G [S]
  kRetKappa,       ///< kappa = C2 / C(q) [-]
  kRetTau,         ///< tau_2 = r2 kappa C(0) [s]
  kVOn,            ///< V_on [V]
  kCreepK,         ///< k_c [N/m]
  kCreepTau,       ///< tau_c = b_c / k_c [s]
  kCoulombF,       ///< F_c [N]
  kIMax,           ///< I_max [A]
  kHystF,          ///< F_h [N]
  kHystX,          ///< x_h = F_h / k_h [m]
  kDriftRate,      ///< r_d [m/s]
  kDriftCurv,      ///< c_d [m/s^2]
  kCurrentOffset,  ///< I_0 [A]
  kAbsKappa1,      ///< kappa_1 [-]
  kAbsTau1,        ///< tau_1 [s]
  kAbsKappa2,      ///< kappa_2 [-]
  kAbsTau2,        ///< tau_2 [s]
};
constexpr int kNumEffectParams = 19;

/// Smoothing velocity of the Coulomb friction [m/s] (fixed, not identified).
constexpr double kCoulombVelocity = 1e-3;
/// Smoothing velocity of |qdot| in the hysteresis element [m/s] (fixed, not identified).
constexpr double kHysteresisVelocity = 1e-5;
/// Voltage above which the current_offset is on (V_s in V^2 / (V^2 + V_s^2)) [V] (fixed).
constexpr double kOffsetVoltage = 50.0;

/// All effect parameters; `active` says which effects are on. The neutral values (effect off
/// or at these values) give the nominal model.
template <typename T>
struct EffectParamsT {
  T v[kNumEffectParams] = {T(1), T(0),    T(0), T(0), T(1), T(0), T(0),   T(1), T(0),   T(1.0),
                           T(0), T(1e-4), T(0), T(0), T(0), T(0), T(0.3), T(0), T(10.0)};
  T& operator[](EffectParamId id) { return v[static_cast<int>(id)]; }
  const T& operator[](EffectParamId id) const { return v[static_cast<int>(id)]; }
  unsigned active = 0;
  bool on(Effect e) const { return (active >> static_cast<int>(e)) & 1u; }
  void enable(Effect e) { active |= 1u << static_cast<int>(e); }
  bool any() const { return active != 0; }

  template <typename U, typename F>
  EffectParamsT<U> map(F f) const {
    EffectParamsT<U> o;
    for (int k = 0; k < kNumEffectParams; ++k) o.v[k] = f(v[k]);
    o.active = active;
    return o;
  }
};
using EffectParams = EffectParamsT<double>;

// ---- Model-file representation -------------------------------------------------------------

struct EffectParamSpec {
  EffectParamId id;
  const char* key;  ///< key in the model file's "parameters", with the unit
  double lower, upper;
};
struct EffectSpec {
  Effect effect;
  const char* name;  ///< "type" in the model file
  std::vector<EffectParamSpec> params;
  int extra_states;  ///< internal states it adds (full simulator)
};
/// The table of effects (indexed by Effect).
const std::vector<EffectSpec>& effect_specs();
const EffectSpec& effect_spec(Effect e);
/// Throws std::invalid_argument listing the valid names.
Effect parse_effect_name(const std::string& name);
/// Reads a model file's `effects` array ({"type": .., "parameters": {key: value}}; other keys
/// are ignored). Throws std::invalid_argument "<source>: effects[k]: ..." for an unknown type,
/// a missing parameter or one outside its bounds.
EffectParams parse_effects(const nlohmann::json& effects, const std::string& source = "effects");
/// {"type": name, "parameters": {...}} of one effect (fixed smoothing constants included).
nlohmann::json effect_json(Effect e, const EffectParams& p);

// ---- Equations -----------------------------------------------------------------------------

/// (u + sqrt(u^2 + w^2))/2: smooth max(u, 0) of width w.
template <typename T>
T smooth_positive(const T& u, const T& w) {
  using std::sqrt;
  return (u + sqrt(u * u + w * w)) / T(2);
}

/// V^2 as it enters the electrostatic force -S(V^2) C'/2 (zipping_threshold: smoothed
/// (V^2 - V_on^2)^+ of width 0.2 V_on^2 + 1 V^2).
template <typename T>
T electrostatic_square(const EffectParamsT<T>& e, const T& V2) {
  if (!e.on(Effect::kZippingThreshold)) return V2;
  const T von2 = e[EffectParamId::kVOn] * e[EffectParamId::kVOn];
  return smooth_positive(V2 - von2, T(0.2) * von2 + T(1.0));
}

/// Terminal current of the series element for the unlimited current u = (V - V_n)/r
/// (amplifier_current_limit: u / (1 + (u/I_max)^4)^(1/4), odd, monotone, |i| < I_max).
template <typename T>
T amplifier_current(const EffectParamsT<T>& e, const T& u) {
  if (!e.on(Effect::kAmplifierCurrentLimit)) return u;
  using std::sqrt;
  const T x = u / e[EffectParamId::kIMax];
  const T x2 = x * x;
  return u / sqrt(sqrt(T(1) + x2 * x2));
}

/// Smoothed |qdot| of the hysteresis element.
template <typename T>
T hysteresis_speed(const T& qdot) {
  using std::sqrt;
  const T v = T(kHysteresisVelocity);
  return sqrt(qdot * qdot + v * v) - v;
}

/// What the effects add at one instant (everything zero for effects that are off).
template <typename T>
struct EffectRates {
  T dH_dq{0};       ///< added to dH/dq: retention pull, creep spring, hysteresis force [N]
  T friction{0};    ///< dissipative force subtracted from pdot (Coulomb friction) [N]
  T y_dot{0};       ///< retention state rate [V/s]
  T xc_dot{0};      ///< creep dashpot rate [m/s]
  T w_dot{0};       ///< hysteresis state rate [1/s]
  T i_node{0};      ///< current drawn from the electrode node by leakage + retention [A]
  T stored{0};      ///< energy stored in the effect branches [J]
  T dissipated{0};  ///< power dissipated in the effect branches (not the series element) [W]
};

/// The effect terms at stroke q, velocity qdot, stack capacitance C and C' = dC/dq, electrode
/// node voltage V_n and internal states (y, x_c, w). C0 = C(q = 0) normalises y.
template <typename T>
EffectRates<T> effect_rates(const EffectParamsT<T>& e, double C0, const T& q, const T& qdot,
                            const T& C, const T& dC_dq, const T& V_n, const T& y, const T& xc,
                            const T& w) {
  using E = EffectParamId;
  using std::tanh;
  EffectRates<T> o;
  if (e.on(Effect::kLeakage)) {
    const T il = e[E::kLeakG] * V_n;
    o.i_node += il;
    o.dissipated += il * V_n;
  }
  if (e.on(Effect::kChargeRetention)) {
    const T& kappa = e[E::kRetKappa];
    const T V2 = y * T(C0) / C;
    o.y_dot = (V_n - V2) / e[E::kRetTau];
    o.i_node += kappa * T(C0) * o.y_dot;
    o.dH_dq -= kappa * V2 * V2 * dC_dq / T(2);
    o.stored += kappa * C * V2 * V2 / T(2);
    o.dissipated += e[E::kRetTau] * kappa * T(C0) * o.y_dot * o.y_dot;
  }
  if (e.on(Effect::kViscoelasticCreep)) {
    const T d = q - xc;
    o.dH_dq += e[E::kCreepK] * d;
    o.xc_dot = d / e[E::kCreepTau];
    o.stored += e[E::kCreepK] * d * d / T(2);
    o.dissipated += e[E::kCreepK] * e[E::kCreepTau] * o.xc_dot * o.xc_dot;
  }
  if (e.on(Effect::kCoulombFriction)) {
    o.friction = e[E::kCoulombF] * tanh(qdot / T(kCoulombVelocity));
    o.dissipated += o.friction * qdot;
  }
  if (e.on(Effect::kHysteresis)) {
    const T& F = e[E::kHystF];
    const T& x = e[E::kHystX];
    const T s = hysteresis_speed(qdot);
    o.dH_dq += F * w;
    o.w_dot = (qdot - s * w) / x;
    o.stored += F * x * w * w / T(2);
    o.dissipated += F * s * w * w;
  }
  return o;
}

/// Whether e carries an output effect (sensor_baseline_drift, current_offset,
/// dielectric_absorption): the fitting integrator applies them to its outputs
/// (add_output_effects); the CVODE simulator does not simulate them.
template <typename T>
bool any_output_effect(const EffectParamsT<T>& e) {
  return e.on(Effect::kSensorBaselineDrift) || e.on(Effect::kCurrentOffset) ||
         e.on(Effect::kDielectricAbsorption);
}

/// Adds the output effects to a record's predicted stroke q and current i, sampled at t with
/// the applied voltage v (linear between samples; the absorption branches start at equilibrium
/// u_k = v[0] and are integrated exactly for the piecewise-linear v). i is the point current
/// at t_k (callers that need the interval mean map it afterwards).
template <typename T>
void add_output_effects(const EffectParamsT<T>& e, double C0, const std::vector<double>& t,
                        const std::vector<double>& v, std::vector<T>& q, std::vector<T>& i) {
  using E = EffectParamId;
  const std::size_t n = t.size();
  if (n == 0) return;
  if (e.on(Effect::kSensorBaselineDrift))
    for (std::size_t k = 0; k < n && k < q.size(); ++k) {
      const T s(t[k] - t[0]);
      q[k] += e[E::kDriftRate] * s + e[E::kDriftCurv] * s * s;
    }
  if (e.on(Effect::kCurrentOffset))
    for (std::size_t k = 0; k < n && k < i.size(); ++k) {
      const double v2 = v[k] * v[k];
      i[k] += e[E::kCurrentOffset] * T(v2 / (v2 + kOffsetVoltage * kOffsetVoltage));
    }
  if (e.on(Effect::kDielectricAbsorption) && i.size() >= n) {
    using std::exp;
    const T kap[2] = {e[E::kAbsKappa1], e[E::kAbsKappa2]};
    const T tau[2] = {e[E::kAbsTau1], e[E::kAbsTau2]};
    for (int b = 0; b < 2; ++b) {
      T u(v[0]);
      for (std::size_t k = 0; k < n; ++k) {
        if (k > 0) {
          const double h = t[k] - t[k - 1];
          const double slope = h > 0 ? (v[k] - v[k - 1]) / h : 0.0;
          const T a = exp(-T(h) / tau[b]);
          u = T(v[k]) - tau[b] * T(slope) + (u - T(v[k - 1]) + tau[b] * T(slope)) * a;
        }
        i[k] += kap[b] * T(C0) * (T(v[k]) - u) / tau[b];
      }
    }
  }
}

}  // namespace hasel::model
