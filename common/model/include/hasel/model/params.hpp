// Parameters of the port-Hamiltonian HASEL model (paper Section II, Table I, eq. (33)).
//
// All quantities are SI. The struct is templated on the scalar type so that identification
// (Ceres Jets) can differentiate the model with respect to any coefficient; `ModelParams` is the
// double instance that files load into.
#pragma once

#include <string>

namespace hasel::model {

/// Coefficients of one spring-damper pair, eq. (33), for direction j = v or h:
///   xi_j(m) = phi1 m + phi0            rest length of the spring          [m]
///   k_j(q)  = theta1 q + theta0        stiffness (q = one pouch's stroke)  [N/m]
///   b_j(q)  = lambda1 l_j(q) + lambda0 damping on l_j                      [N s/m]
template <typename T>
struct SpringDamperT {
  T phi1_m_per_kg{0};
  T phi0_m{0};
  T theta1_N_per_m2{0};
  T theta0_N_per_m{0};
  T lambda1_Ns_per_m2{0};
  T lambda0_Ns_per_m{0};

  /// Applies f to every coefficient (used for scalar casts and value extraction).
  template <typename U, typename F>
  SpringDamperT<U> map(F f) const {
    return {f(phi1_m_per_kg),     f(phi0_m),          f(theta1_N_per_m2), f(theta0_N_per_m),
            f(lambda1_Ns_per_m2), f(lambda0_Ns_per_m)};
  }
};

/// Cross-section of the fluid-filled part of a pouch (geometry.hpp).
enum class GeometryKind {
  kDiamond,  ///< the paper's diamond (eqs. 1-5), model file "diamond" (default)
  kArc,      ///< two circular arcs (Kellaris et al. 2018/2019, Peano-HASEL), model file "arc"
};

/// One pouch (Fig. 2a) and the stack it is part of.
///
/// The rig is a stack of `n_pouches` identical pouches, mechanically in series (strokes add,
/// the same force runs through all) and electrically in parallel (capacitances add, the same
/// voltage across all). See hasel_model.hpp for how that scales H, C and b.
template <typename T>
struct ModelParamsT {
  // Geometry (Table I; A is not published, see README "Parameter choices").
  GeometryKind kind{GeometryKind::kDiamond};  ///< cross-section (not a number: no scalar)
  T L_p_m{0.012};                             ///< pouch length
  T L_e_m{0.006};  ///< electrode length (Table I's 0.06 m cannot fit a 0.012 m pouch)
  T w_m{0.05};     ///< pouch and electrode width
  T t_m{18e-6};    ///< dielectric film thickness
  T A_m2{16e-6};   ///< cross-sectional area of the fluid (constant: incompressible)
  // Electrical.
  T eps_r{2.2};  ///< relative permittivity of the film
  T eps_0_F_per_m{8.85e-12};
  T r_ohm{8000};  ///< series resistance of the electrical port
  // Stack and environment.
  T n_pouches{5};  ///< pouches in series (a real number so A-D can pass through)
  T g_m_per_s2{9.81};
  // Spring-damper pairs, vertical and horizontal (Fig. 3).
  SpringDamperT<T> v{};
  SpringDamperT<T> h{};

  /// Applies f to every number (scalar casts, value extraction from Jets).
  template <typename U, typename F>
  ModelParamsT<U> map(F f) const {
    ModelParamsT<U> o;
    o.kind = kind;
    o.L_p_m = f(L_p_m);
    o.L_e_m = f(L_e_m);
    o.w_m = f(w_m);
    o.t_m = f(t_m);
    o.A_m2 = f(A_m2);
    o.eps_r = f(eps_r);
    o.eps_0_F_per_m = f(eps_0_F_per_m);
    o.r_ohm = f(r_ohm);
    o.n_pouches = f(n_pouches);
    o.g_m_per_s2 = f(g_m_per_s2);
    o.v = v.template map<U>(f);
    o.h = h.template map<U>(f);
    return o;
  }

  /// The same parameters in another scalar type (double -> Jet: constants).
  template <typename U>
  ModelParamsT<U> cast() const {
    return map<U>([](const T& x) { return U(x); });
  }
};

using SpringDamper = SpringDamperT<double>;
using ModelParams = ModelParamsT<double>;

}  // namespace hasel::model
