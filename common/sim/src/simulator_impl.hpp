// The simulator's state and equations (internal), shared by its two integrators:
//  - cvode_stepper.cpp: CVODE (BDF, Newton, block linear solve, root finding);
//  - rosenbrock_stepper.cpp: the one-step Rodas4 method on the tabulated stroke terms.
// simulator.cpp holds the public API, the contact logic, the energy account and the sensor
// delay history, which both integrators use the same way.
#pragma once

#include <ceres/jet.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <string>
#include <utility>
#include <vector>

#include "cvode_parts.hpp"
#include "hasel/model/effects.hpp"
#include "hasel/model/hasel_model.hpp"
#include "hasel/sim/simulator.hpp"
#include "stroke_table.hpp"

namespace hasel::sim {

namespace detail {

constexpr int kN = 7;  // q, p, Q, E_in, E_damp, E_res, int |V i|
using Jet = ceres::Jet<double, kN>;
// With effects: + y (retention), x_c (creep), w (hysteresis), E_effects, E_threshold, int i dt.
constexpr int kNE = 13;
static_assert(kNE == kMaxStates, "cvode_parts.hpp sizes its arrays for the largest state");
constexpr int kY = 7, kXc = 8, kW = 9, kEEff = 10, kEThr = 11, kQDel = 12;
using JetE = ceres::Jet<double, kNE>;

/// The co-energy dH/dx of eq. (13) from the stroke terms (any type with C, dC_dq, dHs_dq):
/// the expressions of HaselModelT::gradient.
template <typename T, typename Terms>
model::StateT<T> co_energy(const Terms& s, const model::StateT<T>& x, const T& m, const T& g) {
  model::StateT<T> e;
  e.q = s.dHs_dq - x.Q * x.Q * s.dC_dq / (T(2) * s.C * s.C) + m * g;
  e.p = x.p / m;
  e.Q = x.Q / s.C;
  return e;
}

/// Right-hand side of the nominal model (state layout kN) given the stroke terms at x[0].
template <typename T, typename Terms>
void nominal_rhs(const Terms& terms, const T& m, const T& r_ohm, const T& g, bool pinned,
                 const T* x, const T& V, T* dx) {
  const model::StateT<T> s{x[0], x[1], x[2]};
  const auto e = co_energy<T>(terms, s, m, g);
  const T i = (V - e.Q) / r_ohm;
  T qdot = e.p;
  T pdot = -e.q - terms.b * e.p;
  if (pinned) {  // at a stop
    qdot = T(0);
    pdot = T(0);
  }
  dx[0] = qdot;
  dx[1] = pdot;
  dx[2] = i;
  dx[3] = V * i;
  dx[4] = terms.b * qdot * qdot;
  dx[5] = r_ohm * i * i;
  using std::abs;
  dx[6] = abs(V * i);
}

/// Right-hand side of the model with effects (state layout kNE) given the stroke terms.
template <typename T, typename Terms>
void effects_rhs(const Terms& terms, const T& m, const T& r_ohm, const T& g,
                 const model::EffectParamsT<T>& e, double C0, bool pinned, const T* x, const T& V,
                 T* dx) {
  const T Vc = x[2] / terms.C;
  const T qdot = x[1] / m;
  const auto r =
      model::effect_rates(e, C0, x[0], qdot, terms.C, terms.dC_dq, Vc, x[kY], x[kXc], x[kW]);
  const T i = model::amplifier_current(e, (V - Vc) / r_ohm);
  const T S = model::electrostatic_square(e, Vc * Vc);
  const T dH_dq = terms.dHs_dq - S * terms.dC_dq / T(2) + m * g + r.dH_dq;
  T qd = qdot;
  T pdot = -dH_dq - terms.b * qdot - r.friction;
  if (pinned) {  // at a stop
    qd = T(0);
    pdot = T(0);
  }
  dx[0] = qd;
  dx[1] = pdot;
  dx[2] = i - r.i_node;
  dx[3] = V * i;
  dx[4] = terms.b * qd * qd;
  dx[5] = (V - Vc) * i;
  using std::abs;
  dx[6] = abs(V * i);
  dx[kY] = r.y_dot;
  dx[kXc] = r.xc_dot;
  dx[kW] = r.w_dot;
  dx[kEEff] = r.dissipated;
  dx[kEThr] = (Vc * Vc - S) * terms.dC_dq / T(2) * qd;
  dx[kQDel] = i;
}

}  // namespace detail

struct Simulator::Impl {
  model::ModelParams params;
  model::EffectParams effects;
  bool with_effects;
  int n;      // state size: kN, or kNE with effects
  double C0;  // C(q = 0): normalisation of the retention state
  model::HaselModel model;
  model::HaselModelT<detail::Jet> jet_model;
  model::HaselModelT<detail::JetE> jet_model_e;
  model::EffectParamsT<detail::JetE> jet_effects;
  SimOptions options;
  double q_max;
  PiecewiseLinear input;
  bool held = true;
  double held_v = 0.0;
  Contact mode = Contact::kNone;
  double t = 0.0;
  std::array<double, detail::kNE> y{};
  std::vector<std::pair<double, double>>
      q_history;  // (t, q) where advance_to returned (sensor_delay)
  EnergyAccount energy;
  std::vector<ContactEvent> events;
  std::string last_error;
  long steps = 0;
  bool needs_init = true;
  bool mode_decided = false;
  std::array<double, detail::kNE> atol{};  // absolute tolerances per state (SimOptions)

  // ---- CVODE (cvode_stepper.cpp) ----
  // CVODE's counters of the runs before the last (Re)Init: CVodeReInit zeroes them.
  std::array<long, 7> banked{};  // nst, nfe, nls, netf, nni, nncf, nje
  double last_tstop = std::numeric_limits<double>::quiet_NaN();
  double t_cvode = 0.0;       // CVODE's internal time: the end of its last step
  bool root_pending = false;  // CVODE found a root beyond the last output time
  bool cvode_fresh = false;   // no step taken since the last (Re)Init
  double root_t = 0.0;
  std::array<double, detail::kNE> root_y{};
  std::array<int, 2> root_found{};
  detail::ContextPtr ctx;
  detail::VectorPtr yv;
  detail::VectorPtr abstol;
  detail::MatrixPtr jac;
  detail::MatrixPtr jsaved;  // the Jacobian of the last evaluation (f_linsys)
  detail::SolverPtr dense_solver;
  detail::BlockSolver block;
  detail::SolverPtr solver;  // the BlockSolver, after dense_solver (freed first)
  detail::CvodePtr cvode;

  // ---- Rodas4 (rosenbrock_stepper.cpp) ----
  detail::StrokeTable table;  // the stroke terms on a grid (cubic Hermite)
  double h_next = 0.0;        // the step the controller proposes next
  bool rodas_kink = true;     // the next step starts at a kink or jump of the input
  long rejected = 0;          // Rodas4 steps rejected by the error test

  Impl(model::ModelParams p, model::EffectParams e, double m, SimOptions o);

  static double model_mass(const model::EffectParams& e, double m) {
    return e.on(model::Effect::kLoadMassError) ? m * e[model::EffectParamId::kMassScale] : m;
  }
  double voltage_at(double tt) const { return held ? held_v : input(tt); }
  bool pinned() const { return mode != Contact::kNone; }

  /// The right-hand sides with the model's own stroke terms (CVODE; T = double or a Jet).
  template <typename T, typename Model>
  void rhs(const Model& m, const T* x, const T& V, T* dx) const {
    detail::nominal_rhs<T>(m.stroke_terms(x[0]), m.mass(), m.params().r_ohm, m.params().g_m_per_s2,
                           pinned(), x, V, dx);
  }
  template <typename T, typename Model>
  void rhs_effects(const Model& m, const model::EffectParamsT<T>& e, const T* x, const T& V,
                   T* dx) const {
    detail::effects_rhs<T>(m.stroke_terms(x[0]), m.mass(), m.params().r_ohm, m.params().g_m_per_s2,
                           e, C0, pinned(), x, V, dx);
  }

  // simulator.cpp: contacts, energy, sensor history.
  double net_force(const double* x) const;
  double effect_storage(const double* x) const;
  void settle_contact();
  void pin(Contact c, double q_stop);
  void release();
  void process_root(const int found[2]);
  void sync_energy();
  void record_history();
  double measured_stroke() const;
  void advance_to(double t_end);
  /// Whether [t0, t1] is too short to integrate (below 1e-12 s at t ~ 1 s): see sliver_step.
  static bool is_sliver(double t0, double t1) {
    return t1 - t0 < 1e-12 * std::max(1.0, std::abs(t0));
  }
  /// One explicit Euler step to t1 (a sliver: its error f'' dt^2 is nothing, and dt is far
  /// below the electrical time constant, so it is stable).
  void sliver_step(double t1);

  // cvode_stepper.cpp
  static int f_rhs(realtype tt, N_Vector yy, N_Vector yd, void* ud);
  static int f_jac(realtype tt, N_Vector yy, N_Vector, SUNMatrix J, void* ud, N_Vector, N_Vector,
                   N_Vector);
  static int f_linsys(realtype tt, N_Vector yy, N_Vector fy, SUNMatrix A, booleantype jok,
                      booleantype* jcur, realtype gamma, void* ud, N_Vector t1, N_Vector t2,
                      N_Vector t3);
  static int f_root(realtype, N_Vector yy, realtype* g, void* ud);
  static void f_err(int, const char* module, const char* function, char* msg, void* ud);
  void setup_cvode();
  void check(int flag, const char* call);
  void init_cvode();
  void set_root_direction();
  std::array<long, 7> counters() const;
  void print_stats() const;
  void advance_cvode(double t_end);

  // rosenbrock_stepper.cpp
  void advance_rosenbrock(double t_end);
};

}  // namespace hasel::sim
