// Port-Hamiltonian model of a stack of HASEL pouches, paper eqs. (6)-(15).
//
// State x = (q, p, Q): stroke of the stack [m] (positive = contraction, lifting the load),
// momentum of the load [kg m/s], charge on the electrodes [C]. Input V [V].
//
// One pouch with stroke q_u (geometry.hpp, capacitance.hpp):
//   H_s,u(q_u) = 1/2 k_v(q_u) (l_v - xi_v(m))^2 + 1/2 k_h(q_u) (l_h - xi_h(m))^2       (6)-(7)
//   xi_j(m) = phi1 m + phi0,  k_j(q_u) = theta1 q_u + theta0,  b_j = lambda1 l_j + lambda0 (33)
//   b_u(q_u) = b_v (dl_v/dq_u)^2 + b_h (dl_h/dq_u)^2     (the two dampers seen through geometry)
// A stack of N identical pouches in series (q = N q_u, same force in each) and in parallel
// electrically (same V, charges add):
//   C(q)   = N C_u(q/N),      dC/dq = C_u'(q/N)
//   H_s(q) = N H_s,u(q/N),    dH_s/dq = H_s,u'(q/N)
//   b(q)   = b_u(q/N) / N     (dissipation N b_u (qdot/N)^2 = b qdot^2)
// Hamiltonian (12):  H = H_s(q) + Q^2 / (2 C(q)) + p^2 / (2m) + m g q
// Co-energy (13):    dH/dq = dH_s/dq - Q^2 C'(q) / (2 C^2) + m g,  dH/dp = p/m,  dH/dQ = Q/C
// Dynamics (14):     qdot = p/m
//                    pdot = -dH/dq - b(q) p/m
//                    Qdot = (V - Q/C) / r
// Outputs: the passive output of (14)-(15) is y = g^T dH/dx = Q/(r C); the current the
// amplifier measures is the terminal current i = Qdot = (V - Q/C)/r. They differ: y V is not the
// port power; V i is. Energy balance (15) in terms of the terminal current:
//   dH/dt = V i - b qdot^2 - r i^2.
#pragma once

#include <cmath>
#include <limits>

#include "hasel/model/capacitance.hpp"
#include "hasel/model/geometry.hpp"
#include "hasel/model/params.hpp"

namespace hasel::model {

template <typename T>
struct StateT {
  T q{0};  ///< stroke of the stack       [m]
  T p{0};  ///< momentum of the load      [kg m/s]
  T Q{0};  ///< electrode charge          [C]
};
using State = StateT<double>;

/// Everything that depends on q alone, for the whole stack.
template <typename T>
struct StrokeTerms {
  PouchGeometry<T> pouch;  ///< geometry of one pouch at q/N
  T C;                     ///< stack capacitance                [F]
  T dC_dq;                 ///< dC/dq                            [F/m]
  T H_s;                   ///< spring energy of the stack        [J]
  T dHs_dq;                ///< dH_s/dq                          [N]
  T b;                     ///< damping on q                     [N s/m]
};

template <typename T>
class HaselModelT {
 public:
  HaselModelT(ModelParamsT<T> params, T load_mass_kg)
      : p_(std::move(params)), m_(std::move(load_mass_kg)) {}

  const ModelParamsT<T>& params() const { return p_; }
  const T& mass() const { return m_; }
  void set_mass(T m) { m_ = std::move(m); }

  /// Stroke of the stack at full zip: the upper end of the physical range [m].
  T full_zip_stroke() const { return p_.n_pouches * model::full_zip_stroke(p_); }

  StrokeTerms<T> stroke_terms(const T& q) const {
    const T qu = q / p_.n_pouches;
    const PouchGeometry<T> g = pouch_geometry(p_, qu, &w_hint_);
    return stroke_terms_from(qu, g, pouch_capacitance(p_, g));
  }

  /// The same terms from one pouch's geometry and capacitance at the pouch stroke qu = q/N,
  /// computed elsewhere (e.g. once per measured sample when the geometry is not estimated).
  StrokeTerms<T> stroke_terms_from(const T& qu, const PouchGeometry<T>& g,
                                   const PouchCapacitance<T>& c) const {
    const T N = p_.n_pouches;
    StrokeTerms<T> o;
    o.pouch = g;
    o.C = N * c.C;
    o.dC_dq = c.dC_dq;
    const T xi_v = p_.v.phi1_m_per_kg * m_ + p_.v.phi0_m;
    const T xi_h = p_.h.phi1_m_per_kg * m_ + p_.h.phi0_m;
    const T dv = g.l_v - xi_v;
    const T dh = g.l_h - xi_h;
    const T k_v = p_.v.theta1_N_per_m2 * qu + p_.v.theta0_N_per_m;
    const T k_h = p_.h.theta1_N_per_m2 * qu + p_.h.theta0_N_per_m;
    o.H_s = N * (k_v * dv * dv + k_h * dh * dh) / T(2);
    o.dHs_dq = p_.v.theta1_N_per_m2 * dv * dv / T(2) + k_v * dv * g.dlv_dq +
               p_.h.theta1_N_per_m2 * dh * dh / T(2) + k_h * dh * g.dlh_dq;
    const T b_v = p_.v.lambda1_Ns_per_m2 * g.l_v + p_.v.lambda0_Ns_per_m;
    const T b_h = p_.h.lambda1_Ns_per_m2 * g.l_h + p_.h.lambda0_Ns_per_m;
    o.b = (b_v * g.dlv_dq * g.dlv_dq + b_h * g.dlh_dq * g.dlh_dq) / N;
    return o;
  }

  T capacitance(const T& q) const { return stroke_terms(q).C; }

  /// H(x), eq. (12).
  T hamiltonian(const StateT<T>& x) const { return hamiltonian(x, stroke_terms(x.q)); }
  T hamiltonian(const StateT<T>& x, const StrokeTerms<T>& s) const {
    return s.H_s + x.Q * x.Q / (T(2) * s.C) + x.p * x.p / (T(2) * m_) + m_ * p_.g_m_per_s2 * x.q;
  }

  /// dH/dx, eq. (13).
  StateT<T> gradient(const StateT<T>& x) const { return gradient(x, stroke_terms(x.q)); }
  StateT<T> gradient(const StateT<T>& x, const StrokeTerms<T>& s) const {
    StateT<T> e;
    e.q = s.dHs_dq - x.Q * x.Q * s.dC_dq / (T(2) * s.C * s.C) + m_ * p_.g_m_per_s2;
    e.p = x.p / m_;
    e.Q = x.Q / s.C;
    return e;
  }

  /// xdot = (J - R) dH/dx + g V, eq. (14).
  StateT<T> dynamics(const StateT<T>& x, const T& V) const {
    const auto s = stroke_terms(x.q);
    const auto e = gradient(x, s);
    StateT<T> d;
    d.q = e.p;
    d.p = -e.q - s.b * e.p;
    d.Q = (V - e.Q) / p_.r_ohm;
    return d;
  }

  /// Terminal current i = Qdot = (V - Q/C)/r: what the amplifier's monitor measures [A].
  T terminal_current(const StateT<T>& x, const T& V) const {
    return (V - x.Q / capacitance(x.q)) / p_.r_ohm;
  }
  /// Passive output y = g^T dH/dx = Q/(r C) of eq. (15) [A].
  T passive_output(const StateT<T>& x) const { return x.Q / (p_.r_ohm * capacitance(x.q)); }

  /// Static force balance at stroke q with p = 0 and Q = C V (eq. 13 with dH/dq = 0):
  /// dH_s/dq + m g = V^2 C'/2. Returns V^2 [V^2]; negative when no voltage can hold q
  /// (the springs and gravity alone would push the stack beyond q).
  T static_voltage_squared(const T& q) const {
    const auto s = stroke_terms(q);
    return T(2) * (s.dHs_dq + m_ * p_.g_m_per_s2) / s.dC_dq;
  }

 private:
  ModelParamsT<T> p_;
  T m_;
  // Warm start of the geometry solve (eq. 5 inverse): the last solution. It changes only the
  // starting point of a solve that converges to 1e-15 of L_p, so results do not depend on the
  // call history beyond rounding; it makes a model object unsafe to share between threads.
  mutable double w_hint_ = std::numeric_limits<double>::quiet_NaN();
};

using HaselModel = HaselModelT<double>;

}  // namespace hasel::model
