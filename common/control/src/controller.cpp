#include "hasel/control/controller.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace hasel::control {

IdaPbcController::IdaPbcController(const model::ModelParams& params, ControllerConfig config)
    : model_(params, config.nominal_mass_kg), cfg_(std::move(config)) {
  if (!(cfg_.nominal_mass_kg > 0) || !(cfg_.period_s > 0) || !(cfg_.v_max_V > cfg_.v_min_V))
    throw std::invalid_argument("IdaPbcController: invalid mass, period or voltage limits");
  // The model is evaluated only inside its physical range; estimates outside are clamped.
  q_lo_ = 0.0;
  q_hi_ = 0.98 * model_.full_zip_stroke();
  last_safe_V_ = cfg_.v_min_V;
}

void IdaPbcController::reset(double x_c_C) {
  x_c_ = x_c_C;
  last_safe_V_ = cfg_.v_min_V;
}

void IdaPbcController::equilibrium(const RefSample& r, double* Q_star, double* V_star) const {
  const double q = std::clamp(r.q_m, q_lo_, q_hi_);
  const auto s = model_.stroke_terms(q);
  const double g = model_.params().g_m_per_s2;
  // dH/dq = dH_s/dq - Q^2 C'/(2 C^2) + m g = -(m q'' + b q') with Q = C V  (13), (14)
  double force = s.dHs_dq + model_.mass() * g;
  if (cfg_.feedforward) force += model_.mass() * r.ddq_mps2 + s.b * r.dq_mps;
  double V2 = 2.0 * force / s.dC_dq;
  if (!std::isfinite(V2) || V2 < 0) V2 = 0;  // no voltage can hold q*: the springs do it
  const double V = std::min(std::sqrt(V2), cfg_.v_max_V);
  *V_star = V;
  *Q_star = s.C * V;
}

double IdaPbcController::ida_pbc_part(const ControlInput& in, ControlOutput* o) const {
  const auto& k = cfg_.gains;
  const double r = model_.params().r_ohm;
  const double m = model_.mass();
  const RefSample& ref = cfg_.feedforward ? in.ref_lead : in.ref;
  equilibrium(ref, &o->Q_star_C, &o->V_star_V);
  const double q = std::clamp(in.q_m, q_lo_, q_hi_);
  const double C = model_.capacitance(q);
  const double e = in.q_m - in.ref.q_m;  // position error against the present reference
  // p* = 0 in the paper (regulation); the tracking variants use p* = m q*'.
  const double p_star = (cfg_.feedforward || cfg_.reference_velocity) ? m * ref.dq_mps : 0.0;
  const double v_err = (in.p_kgmps - p_star) / m;
  // (23)
  return -k.alpha1_A_per_N * r * k.kp_N_per_m * e - k.kQ_per_F * (in.Q_C - o->Q_star_C) +
         in.Q_C / C - k.alpha2_C_per_m * r * v_err;
}

bool IdaPbcController::initialise_output(const ControlInput& in, double v_present_V) {
  const auto& k = cfg_.gains;
  const RefSample& ref = cfg_.feedforward ? in.ref_lead : in.ref;
  const bool finite = std::isfinite(in.q_m) && std::isfinite(in.p_kgmps) && std::isfinite(in.Q_C) &&
                      std::isfinite(ref.q_m) && std::isfinite(ref.dq_mps) &&
                      std::isfinite(ref.ddq_mps2) && std::isfinite(v_present_V);
  if (!cfg_.integral_action || !(k.Ki_ohm_per_F > 0) || !finite) return false;
  ControlOutput o;
  const double beta = ida_pbc_part(in, &o);
  if (!std::isfinite(beta)) return false;
  const double v = std::clamp(v_present_V, cfg_.v_min_V, cfg_.v_max_V);
  const double span = cfg_.v_max_V - cfg_.v_min_V;
  const double u_i = std::clamp(v - beta, -span, span);
  const double r = model_.params().r_ohm;
  const double sign = cfg_.integral_form == IntegralForm::kCorrected ? -1.0 : +1.0;
  // u_i = sign K_i / r (Q - x_c)
  x_c_ = in.Q_C - u_i * r / (sign * k.Ki_ohm_per_F);
  last_safe_V_ = v;
  return true;
}

ControlOutput IdaPbcController::step(const ControlInput& in) {
  ControlOutput o;
  const auto& k = cfg_.gains;
  const double r = model_.params().r_ohm;
  const double m = model_.mass();
  const RefSample& ref = cfg_.feedforward ? in.ref_lead : in.ref;
  const bool finite = std::isfinite(in.q_m) && std::isfinite(in.p_kgmps) && std::isfinite(in.Q_C) &&
                      std::isfinite(ref.q_m) && std::isfinite(ref.dq_mps) &&
                      std::isfinite(ref.ddq_mps2);
  if (!finite) {
    // Never turn a bad sample into a bad command: hold the last good one, freeze x_c.
    o.input_fault = true;
    o.v_unsat_V = std::numeric_limits<double>::quiet_NaN();
    o.v_cmd_V = std::clamp(last_safe_V_, cfg_.v_min_V, cfg_.v_max_V);
    o.x_c_C = x_c_;
    o.saturated = true;
    return o;
  }
  const double beta = ida_pbc_part(in, &o);
  const double e = in.q_m - in.ref.q_m;
  const double p_star = (cfg_.feedforward || cfg_.reference_velocity) ? m * ref.dq_mps : 0.0;
  const double v_err = (in.p_kgmps - p_star) / m;
  // (31) with the sign of (27)+(29) (corrected) or as printed; (32) for x_c.
  double u_i = 0;
  double x_c_rate = 0;
  if (cfg_.integral_action) {
    const double sign = cfg_.integral_form == IntegralForm::kCorrected ? -1.0 : +1.0;
    u_i = sign * k.Ki_ohm_per_F / r * (in.Q_C - x_c_);
    // (32) uses the same p* as (23): then x_c' = -(a1 kp e + a2 (p - p*)/m) is the passive
    // output of the target system, which the IDA-PBC part alone drives to zero along a ramp (a
    // constant lag e = -a2 (v - v*)/(a1 kp)); x_c then does not wind up during ramps.
    const double v_int = v_err;
    x_c_rate = -k.alpha1_A_per_N * k.kp_N_per_m * e - k.alpha2_C_per_m * v_int;
  }
  const double v_unsat = beta + u_i;
  o.v_unsat_V = v_unsat;
  o.u_i_V = u_i;
  double v = std::isfinite(v_unsat) ? v_unsat : last_safe_V_;
  o.saturated = !(v >= cfg_.v_min_V && v <= cfg_.v_max_V);
  v = std::clamp(v, cfg_.v_min_V, cfg_.v_max_V);
  o.v_cmd_V = v;
  if (cfg_.integral_action && std::isfinite(x_c_rate)) {
    // Anti-windup by conditional integration: du_i/dx_c = -sign K_i / r, so in the corrected
    // form a growing x_c raises V. Do not integrate further into the limit that is active.
    const double dV_dxc = (cfg_.integral_form == IntegralForm::kCorrected ? 1.0 : -1.0);
    const bool into_upper = v_unsat > cfg_.v_max_V && dV_dxc * x_c_rate > 0;
    const bool into_lower = v_unsat < cfg_.v_min_V && dV_dxc * x_c_rate < 0;
    if (!into_upper && !into_lower) x_c_ += x_c_rate * cfg_.period_s;
    // And keep |u_i| within the output range, so that x_c can never hold more authority than
    // the amplifier has (bounds the recovery after a long saturation).
    if (k.Ki_ohm_per_F > 0) {
      const double span = (cfg_.v_max_V - cfg_.v_min_V) * r / k.Ki_ohm_per_F;
      x_c_ = std::clamp(x_c_, in.Q_C - span, in.Q_C + span);
    }
  }
  o.x_c_C = x_c_;
  last_safe_V_ = v;
  return o;
}

}  // namespace hasel::control
