// IDA-PBC position controller of the HASEL actuator, paper eqs. (20)-(23), with the integral
// action of eqs. (25)-(32) and an optional reference feedforward (not in the paper).
//
//   V = -a1 r kp (q - q*) - kQ (Q - Q*) + Q/C(q) - a2 r (p - p*)/m + u_i            (23)
//
// Q* is the charge of the controller's OWN model at equilibrium: dH/dq(q*, 0, Q*) = 0, i.e.
// Q* = C(q*) V*, V*^2 = static_voltage_squared(q*) (its nominal load mass, which may differ from
// the plant). The paper regulates to an equilibrium, p* = 0. The feedforward variant instead
// takes the dynamic equilibrium along the reference: dH/dq(q*, Q*) = -(m q*'' + b(q*) q*'), so
// V*^2 = 2 (dH_s/dq + m g + m q*'' + b q*') / C'(q*), and p* = m q*'.
//
// Integral action (IA). The print says u_i = +(1/r) K_i (Q - x_c), x_c' = -a1 kp e - a2 p/m
// (31)-(32). With K_i > 0 this pushes the voltage the WRONG way for a persistent position error:
// a heavier load (e < 0) makes x_c grow, Q - x_c shrink, u_i fall. It is also inconsistent with
// the paper's own (27) + (29): [J_c1 - R_c1] K_i (x_a - x_c) = -(1/r) K_i (Q - x_c). We implement
// the form that follows from (27) with (29) (Ferguson et al., ref. [17]):
//   u_i = -(1/r) K_i (Q - x_c),     x_c' = -a1 kp (q - q*) - a2 (p - p*)/m
// whose only equilibrium has q = q* whatever the constant load force (x_c' = 0 <=> e = 0 at
// p = p*). See README "Integral action" for the derivation and the as-printed comparison (kept as
// IntegralForm::kAsPrinted for the test that shows it fails).
//
// Discrete-time reading of the gains (the electrical port settles in r C ~ 4 us << T = 1 ms, so
// over one control period Q_{k+1} = C(q) V_k):
//   Q_{k+1} - Q* = (1 - kQ C)(Q_k - Q*) - C (Kp e + Kd e') + ...,  Kp = a1 r kp, Kd = a2 r
// so kQ C is the fraction of the charge error removed per period (stable for 0 < kQ C < 2), the
// static voltage per metre of error is Kp / (kQ C), and the IA acts with time constant r^2 / K_i
// relative to the proportional charge action.
#pragma once

#include <string>

#include "hasel/control/reference.hpp"
#include "hasel/model/hasel_model.hpp"

namespace hasel::control {

enum class IntegralForm {
  kCorrected,  ///< u_i = -(K_i/r)(Q - x_c): from (27)+(29); rejects a constant load force
  kAsPrinted,  ///< u_i = +(K_i/r)(Q - x_c): eq. (31) as printed; kept to document its failure
};

/// Gains in SI. Only the products a1 kp and a2 enter (23); kp and a1 are kept apart to follow
/// the paper's H_d (20) and J_d.
struct IdaPbcGains {
  double kp_N_per_m = 1000.0;    ///< position stiffness of H_d (20)          [N/m]
  double alpha1_A_per_N = 0.4;   ///< a1 of J_d: charge rate per unit force    [A/N]
  double alpha2_C_per_m = 10.0;  ///< a2 of J_d: damping injection             [A s/m = C/m]
  double kQ_per_F = 1.7e9;       ///< charge stiffness of H_d (20)            [1/F = V/C]
  double Ki_ohm_per_F = 0.0;     ///< integral gain K_i of (25), 0 = no IA     [ohm/F]
};

struct ControllerConfig {
  std::string name = "ida_pbc";
  IdaPbcGains gains;
  bool integral_action = false;
  IntegralForm integral_form = IntegralForm::kCorrected;
  bool feedforward = false;         ///< dynamic equilibrium Q* and p* = m q*' (beyond the paper)
  bool reference_velocity = false;  ///< p* = m q*' in (23), (32) (implied by feedforward)
  double feedforward_lead_s = 0.0;  ///< evaluate the reference this far ahead (ZOH + slew delay)
  double v_min_V = 0.0;
  double v_max_V = 10000.0;
  double nominal_mass_kg = 0.2;  ///< the controller's belief of the load
  double period_s = 1e-3;        ///< control period (integration step of x_c)
};

/// What the controller sees each period (estimates, not truth).
struct ControlInput {
  double t_s = 0;
  double q_m = 0;      ///< estimated stroke
  double p_kgmps = 0;  ///< estimated momentum (nominal mass x velocity)
  double Q_C = 0;      ///< estimated charge
  RefSample ref;       ///< reference at t (and at t + lead when the feedforward asks for it)
  RefSample ref_lead;
};

struct ControlOutput {
  double v_cmd_V = 0;    ///< saturated command in [v_min, v_max]
  double v_unsat_V = 0;  ///< before saturation (may be non-finite if the inputs were)
  double Q_star_C = 0;
  double V_star_V = 0;
  double u_i_V = 0;  ///< integral-action part
  double x_c_C = 0;  ///< integral state after this update
  bool saturated = false;
  bool input_fault = false;  ///< a non-finite input: the output falls back to a safe value
};

class IdaPbcController {
 public:
  IdaPbcController(const model::ModelParams& params, ControllerConfig config);

  /// One control period: inputs at t_k -> the voltage to hold over [t_k, t_k + T).
  ControlOutput step(const ControlInput& in);
  void reset(double x_c_C = 0.0);
  /// Bumpless start from a loaded actuator: sets the integral state x_c so that step(in), with
  /// the state unchanged, commands v_present_V (the voltage the amplifier applies now), within
  /// the authority the anti-windup allows |u_i| <= v_max - v_min. (23) at the input gives the
  /// IDA-PBC part beta; u_i = v_present - beta; x_c = Q -/+ u_i r / K_i (corrected / as printed).
  /// Returns false (nothing changed) without integral action or with non-finite inputs: then
  /// there is no state that could carry the present output.
  bool initialise_output(const ControlInput& in, double v_present_V);

  /// Equilibrium charge and voltage of the controller's model at reference r (23): static when
  /// the feedforward is off, dynamic (m q*'' + b q*') when on. V* is clamped to [0, v_max].
  void equilibrium(const RefSample& r, double* Q_star, double* V_star) const;

  const ControllerConfig& config() const { return cfg_; }
  const model::HaselModel& model() const { return model_; }
  double integral_state() const { return x_c_; }

 private:
  model::HaselModel model_;
  ControllerConfig cfg_;
  /// (23) without u_i at `in`, and the equilibrium it uses.
  double ida_pbc_part(const ControlInput& in, ControlOutput* o) const;

  double q_lo_, q_hi_;
  double x_c_ = 0;
  double last_safe_V_ = 0;
};

}  // namespace hasel::control
