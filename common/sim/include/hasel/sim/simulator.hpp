// Time integration of the HASEL port-Hamiltonian model (hasel_model.hpp, eq. (14)) with
// SUNDIALS CVODE: BDF, Newton iteration, SUNDIALS dense linear solver, Jacobian by automatic
// differentiation (Ceres Jets through the templated model).
//
// Why CVODE: the electrical time constant r C is a few microseconds while the mechanics take
// tens of milliseconds, so the system is stiff and explicit methods need microsecond steps.
//
// Contact constraints. The pouch cannot extend past q = 0 (the film is inextensible) nor zip
// past full zip (q = q_max). Both are unilateral contacts, found by CVODE's root finding:
//  - free flight hits a stop -> inelastic impact (the kinetic energy p^2/2m is recorded as
//    impact loss), q pinned to the stop, p = 0;
//  - while pinned, qdot = pdot = 0 and the charge dynamics go on; the contact releases when
//    the net force -dH/dq turns away from the stop.
// Energy accounting integrates the port power V i, the mechanical dissipation b qdot^2 and the
// resistive loss r i^2 with the state, so that eq. (15) can be checked:
//   H(T) - H(0) = E_in - E_damping - E_resistive - E_impact + E_load_changes.
//
// Effects (hasel/model/effects.hpp, the model file's `effects` array). Constructed with a
// non-empty model::EffectParams, the simulator integrates the extended model
//   x = (q, p, Q, y, x_c, w): retention branch, creep dashpot, hysteresis state;
//   V_c = Q/C,  i = sat((V - V_c)/r)          (amplifier_current_limit; else (V - V_c)/r)
//   Qdot = i - G V_c - kappa C(0) ydot        (leakage, charge_retention)
//   pdot = -(dH_s/dq - S(V_c^2) C'/2 + m' g + effect forces) - b qdot - F_c tanh(qdot/v_eps)
// with the rates of model::effect_rates, the mass m' = s_m m (load_mass_error), and the sensor
// delay on the measured stroke only (SimPoint::q_meas_m: q(t - tau_d), linear interpolation
// between the times advance_to returned at). H then includes the branches' storage, the
// series element's loss is (V - V_c) i, and the account books the branches' dissipation
// (effect_dissipation_J) and the work of the zipping threshold (threshold_work_J). Without
// effects the nominal three-state path runs unchanged.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "hasel/model/effects.hpp"
#include "hasel/model/hasel_model.hpp"
#include "hasel/sim/input_signal.hpp"

namespace hasel::sim {

/// The time integrator. kCvode: SUNDIALS CVODE (BDF, Newton, root finding), the reference.
/// kRodas4: the one-step Rosenbrock method Rodas4 on the tabulated stroke terms (see
/// src/rosenbrock_stepper.cpp): no history to restart at the input's kinks, so a plant tick
/// with a new input each period costs microseconds instead of CVODE's restart.
enum class Integrator { kCvode = 0, kRodas4 = 1 };
const char* to_string(Integrator i);
/// "cvode" or "rodas4"; std::invalid_argument naming the value otherwise.
Integrator parse_integrator(const std::string& name);

struct SimOptions {
  Integrator integrator = Integrator::kCvode;
  double rtol = 1e-8;  ///< CVODE's relative tolerance
  double atol_q_m = 1e-11;
  double atol_p_kgmps = 1e-11;
  double atol_Q_C = 1e-16;
  double atol_energy_J = 1e-13;
  double max_step_s = 0.0;  ///< largest step in free flight; 0: no limit
  /// Largest step while pinned on a stop. Without it steps grow to tens of ms while only the
  /// charge moves, and the first kink of the input after that fails the error test at hmin.
  double max_step_pinned_s = 1e-3;
  long max_steps_per_call = 200000;
  /// CVODE's Newton convergence coefficient (CVodeSetNonlinConvCoef; CVODE's default 0.1).
  /// A looser Newton solve leaves an iteration error that the local error test then sees:
  /// on bench_sim's case (rtol 1e-6) 0.1 takes 2603 steps with 215 error-test failures,
  /// 0.01 takes 1076 steps with 31 (results within the same error of the reference).
  double nonlin_conv_coef = 0.01;
  /// Largest BDF order (CVodeSetMaxOrd; CVODE's default 5). Order 5 pays on long smooth
  /// stretches (bench_sim at rtol 1e-6: order 3 takes 40 % longer); an input that kinks
  /// every control period restarts CVODE at order 1 each period and high-order steps fail
  /// their error test at the kinks, so the closed loop asks for 3 (control::run_closed_loop).
  int max_order = 5;
  /// Rodas4's relative tolerance on the dynamic states (its own: the step control of a
  /// one-step method is not CVODE's; the absolute tolerances atol_* are shared). These
  /// defaults (rodas_*: 1e-5, 0.5, 1e-3, 1e-6) close the energy balance (15) to 1e-6 of
  /// int |V i| dt also on ideal voltage jumps (tests/sim: test_sim_fuzz) and keep the plant
  /// within 0.001 um and 0.002 uA of the rtol 1e-8 CVODE reference along Fig. 8 and 7 Hz, at
  /// ~38 steps per 1 ms tick. plant_tick_options() is the plant service's cheaper set.
  double rodas_rtol = 1e-5;
  /// Rodas4's first step after a kink or jump of the input, a contact switch or a load
  /// change, as a multiple of the electrical time constant 1/|dQdot/dQ| (= r C nominally).
  double rodas_kink_factor = 0.5;
  /// Rodas4's tolerance of the energy integrals (eq. 15's terms) against a step's energy
  /// throughput (the increment of int |V i| dt), and of the step's energy balance (15)
  /// against it: the per-step errors then add up to a fraction of int |V i| dt.
  double rodas_energy_rtol = 1e-3;
  double rodas_balance_rtol = 1e-6;
};

/// The plant simulator service's options for a model without effects (integrator Rodas4
/// unless `integrator` says otherwise): the per-step energy and balance tests loosened
/// (rodas_energy_rtol 1, _balance 1e-2), rodas_rtol 1e-3, and the first step after a kink 2 r C.
/// The plant's input is the amplifier's slew ramp and hold, two kinks per 1 ms tick; there this
/// takes ~8 steps per tick instead of ~38, and along closed-loop Fig. 8, 7 Hz and the Fig. 11
/// load step stays within 0.001 um (stroke) and 0.04 uA (current) of the rtol 1e-8 CVODE
/// reference, with (15) closing to ~1e-5 of int |V i| dt (tests/sim test_sim_tick asserts
/// 0.3 um, 2 uA and 5e-5; docs/simulator.md has the figures). With effects (`with_effects`),
/// or for ideal voltage jumps, the defaults above. CVODE's settings:
/// max_order 3 (an input that kinks every period, as control::run_closed_loop) and 50000
/// steps per call.
/// `with_effects`: a model with effects keeps the default Rodas4 tolerances.
SimOptions plant_tick_options(Integrator integrator = Integrator::kRodas4,
                              bool with_effects = false);

enum class Contact { kNone = 0, kRest = 1, kFullZip = 2 };
const char* to_string(Contact c);

struct ContactEvent {
  double t_s;
  Contact contact;       ///< the stop involved
  bool entering;         ///< true: impact / pinned; false: released
  double impact_loss_J;  ///< kinetic energy lost at an impact
};

struct EnergyAccount {
  double input_J = 0;        ///< int V i dt
  double damping_J = 0;      ///< int b qdot^2 dt
  double resistive_J = 0;    ///< int r i^2 dt
  double impact_J = 0;       ///< kinetic energy removed at impacts with the stops
  double load_change_J = 0;  ///< jump of H when the load mass changes
  double abs_input_J = 0;    ///< int |V i| dt: the scale for energy-balance errors
  double effect_dissipation_J =
      0;  ///< dissipated in effect branches (leakage, r2, dashpot, friction, slip)
  double threshold_work_J = 0;  ///< int (V_c^2 - S(V_c^2)) C'/2 qdot dt (zipping_threshold)

  /// H(T) - H(0) predicted by the balance (eq. 15 plus the recorded jumps).
  double predicted_change_J() const {
    return input_J - damping_J - resistive_J - impact_J + load_change_J - effect_dissipation_J -
           threshold_work_J;
  }
};

struct SimPoint {
  double t_s, v_V, q_m, p_kgmps, Q_C, i_A, H_J;  ///< H includes the effects' storage
  Contact contact;
  double q_meas_m = 0;  ///< stroke the sensor reports (q delayed by sensor_delay; else q)
};

class SimulatorError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// Resumable simulator: set an input, advance to a time, read the state; repeat.
class Simulator {
 public:
  Simulator(model::ModelParams params, double load_mass_kg, SimOptions options = {});
  /// With effects (see the header comment); an empty set is the nominal simulator.
  Simulator(model::ModelParams params, model::EffectParams effects, double load_mass_kg,
            SimOptions options = {});
  ~Simulator();
  Simulator(Simulator&&) noexcept;
  Simulator& operator=(Simulator&&) noexcept;
  Simulator(const Simulator&) = delete;
  Simulator& operator=(const Simulator&) = delete;

  /// Restarts at time t0 from state x0 (default: rest, uncharged).
  void reset(const model::State& x0 = {}, double t0_s = 0.0);
  /// Holds V constant from now on (zero-order hold; a jump if it differs).
  void set_voltage(double v_V);
  /// Follows a piecewise-linear signal from now on (stops exactly at its knots).
  void set_input(PiecewiseLinear signal);
  /// Changes the load mass now (the paper's disturbance experiment). Momentum is kept. With
  /// load_mass_error the model's mass is s_m m_kg.
  void set_load_mass(double m_kg);
  /// Integrates to t_s >= time().
  void advance_to(double t_s);

  double time() const;
  model::State state() const;
  double voltage() const;    ///< input at the current time
  double load_mass() const;  ///< the model's mass (s_m times the set load with load_mass_error)
  Contact contact() const;
  /// Charge delivered through the terminals since reset plus the initial Q (= Q without
  /// leakage / retention): (delivered(t2) - delivered(t1)) / (t2 - t1) is the mean current.
  double delivered_charge() const;
  const model::EffectParams& effects() const;
  SimPoint sample() const;
  const EnergyAccount& energy() const;
  const std::vector<ContactEvent>& contact_events() const;
  const model::HaselModel& model() const;
  /// Steps since construction: CVODE's over all restarts (each input, load change and contact
  /// switch re-initialises CVODE, which zeroes its own counter), or Rodas4's accepted steps.
  long steps_taken() const;
  /// Rodas4's steps rejected by the error test since construction (0 with CVODE).
  long steps_rejected() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

struct LoadChange {
  double t_s;
  double mass_kg;
};

/// Simulates `input` from rest over [0, duration] and samples every 1/rate.
std::vector<SimPoint> simulate(const model::ModelParams& params, double load_mass_kg,
                               const PiecewiseLinear& input, double duration_s,
                               double output_rate_Hz, const std::vector<LoadChange>& loads = {},
                               const SimOptions& options = {}, EnergyAccount* energy_out = nullptr);
/// The same with effects (a model file's `effects`, see model::parse_effects).
std::vector<SimPoint> simulate(const model::ModelParams& params, const model::EffectParams& effects,
                               double load_mass_kg, const PiecewiseLinear& input, double duration_s,
                               double output_rate_Hz, const std::vector<LoadChange>& loads = {},
                               const SimOptions& options = {}, EnergyAccount* energy_out = nullptr);

}  // namespace hasel::sim
