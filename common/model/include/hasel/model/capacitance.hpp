// Capacitance of one pouch, paper eqs. (9)-(11).
//
//   C_z  = eps_r eps_0 w l_e / (2t)                                               (9)
//   C_uz = int_0^{(L_e - l_e) cos(alpha)} eps_r eps_0 w tan(alpha) / (2t + 2x tan(alpha)) dx (10)
//        = (eps_r eps_0 w / 2) ln(1 + (L_e - l_e) sin(alpha) / t)      (closed form of (10))
//   C    = C_z + C_uz                                                             (11)
//
// The paper does not define alpha. We take the angle between a film and the pouch's axis at
// the zipping front: for the diamond its half-angle, tan(alpha) = l_h / l_v, so
// sin(alpha) = l_h / s with s = L_p - l_e (because l_v^2 + l_h^2 = s^2); for the circular-arc
// cross-section the arc's half-angle (the films leave the front at that angle to the chord).
// Both come from the geometry (PouchGeometry::sin_a). Units: F.
#pragma once

#include <cmath>

#include "hasel/model/geometry.hpp"

namespace hasel::model {

template <typename T>
struct PouchCapacitance {
  T C;      ///< C_z + C_uz                                [F]
  T C_z;    ///< zipped part, eq. (9)                      [F]
  T C_uz;   ///< unzipped part, eq. (10)                   [F]
  T dC_dq;  ///< dC/dq with q the pouch's stroke           [F/m]
};

namespace detail {
/// ln(1 + x), continued linearly below x = -1/2. Inside the physical range x >= 0; the
/// continuation only keeps trial states beyond full zip finite.
template <typename T>
T safe_log1p(const T& x, T* dlog_dx) {
  using std::log;
  if (scalar_value(x) < -0.5) {
    *dlog_dx = T(2);
    return T(std::log(0.5)) + T(2) * (x + T(0.5));
  }
  *dlog_dx = T(1) / (T(1) + x);
  return log(T(1) + x);
}
}  // namespace detail

template <typename T>
PouchCapacitance<T> pouch_capacitance(const ModelParamsT<T>& p, const PouchGeometry<T>& g) {
  const T eps = p.eps_r * p.eps_0_F_per_m;
  const T k_z = eps * p.w_m / (T(2) * p.t_m);
  PouchCapacitance<T> o;
  o.C_z = k_z * g.l_e;
  const T& sin_a = g.sin_a;
  const T& dsin_dq = g.dsina_dq;
  const T free_len = p.L_e_m - g.l_e;
  const T x = free_len * sin_a / p.t_m;
  const T dx_dq = (-g.dle_dq * sin_a + free_len * dsin_dq) / p.t_m;
  T dlog_dx;
  const T lg = detail::safe_log1p(x, &dlog_dx);
  o.C_uz = eps * p.w_m / T(2) * lg;
  o.C = o.C_z + o.C_uz;
  o.dC_dq = k_z * g.dle_dq + eps * p.w_m / T(2) * dlog_dx * dx_dq;
  return o;
}

}  // namespace hasel::model
