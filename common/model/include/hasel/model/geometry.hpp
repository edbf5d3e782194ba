// Diamond-pouch geometry of one HASEL pouch, paper eqs. (1)-(5).
//
// Constraints (eq. 2), with s = L_p - l_e the unzipped film length:
//   A = l_v l_h / 2,    s^2 = l_v^2 + l_h^2.
// Eqs. (3)-(4) solve them for l_h and l_v. We evaluate the same roots in an equivalent form that
// has no cancellation and no singular derivative. With the internal coordinate
//   w = l_v - l_h = sqrt(s^2 - 4A),   u = l_v + l_h = sqrt(s^2 + 4A) = sqrt(w^2 + 8A),
// we get  l_v = (u + w)/2,  l_h = (u - w)/2,  s = sqrt(w^2 + 4A),  l_e = L_p - s,
// which squares back to exactly eqs. (3)-(4). The stroke (eq. 1, q = 0 at rest) is
//   q(w) = L_v - (l_e + l_v),   L_v = l_v(l_e = 0).
// q is strictly decreasing in w on the whole real line (dq/dw = w/s - (1 + w/u)/2 < 0), so the
// inverse l_e(q) = Omega^{-1}(q) of eq. (5) is a 1-D monotone root solve in w. At the square
// diamond (w = 0, l_e = L_p - 2 sqrt(A)) dq/dl_e is infinite but dq/dw = -1/2, so all
// derivatives with respect to q stay finite there: dl_v/dq -> -1, dl_h/dq -> +1, dl_e/dq -> 0.
//
// The map w -> q is smooth beyond both ends of the physical range (q < 0 means a pouch longer
// than at rest, w < 0 a diamond taller than wide). The simulator keeps trajectories inside
// [0, q_full_zip] by contact constraints; the smooth extension only means that an integrator's
// trial step slightly outside never produces NaN.
//
// The physical range is 0 <= l_e <= l_e,max = min(L_e, L_p - 2 sqrt(A)): zipping stops when the
// electrodes are fully zipped or when the diamond becomes a square, whichever comes first.
#pragma once

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "hasel/model/params.hpp"

namespace hasel::model {

/// Scalar value of a double or of a Ceres Jet (its `.a`).
inline double scalar_value(double x) { return x; }
template <typename J>
auto scalar_value(const J& x) -> decltype(x.a) {
  return x.a;
}

/// Geometry of one pouch at one stroke, with first derivatives with respect to that stroke.
template <typename T>
struct PouchGeometry {
  T w;       ///< l_v - l_h, the internal coordinate                       [m]
  T s;       ///< unzipped film length L_p - l_e                           [m]
  T l_e;     ///< zipped electrode length                                  [m]
  T l_v;     ///< vertical diagonal of the diamond                         [m]
  T l_h;     ///< horizontal diagonal of the diamond                       [m]
  T dle_dq;  ///< dl_e/dq                                                  [-]
  T dlv_dq;  ///< dl_v/dq                                                  [-]
  T dlh_dq;  ///< dl_h/dq                                                  [-]
  T dq_dw;   ///< dq/dw (always negative)                                  [-]
};

namespace detail {

template <typename T>
struct FromW {
  T s, u, l_e, l_v, l_h, q, dq_dw;
};

template <typename T>
FromW<T> from_w(const ModelParamsT<T>& p, const T& w, const T& L_v) {
  using std::sqrt;
  FromW<T> o;
  o.s = sqrt(w * w + T(4) * p.A_m2);
  o.u = sqrt(w * w + T(8) * p.A_m2);
  o.l_v = (o.u + w) / T(2);
  o.l_h = (o.u - w) / T(2);
  o.l_e = p.L_p_m - o.s;
  o.q = L_v - (o.l_e + o.l_v);
  o.dq_dw = w / o.s - (T(1) + w / o.u) / T(2);
  return o;
}

}  // namespace detail

/// w at a given zipped length l_e (any l_e with (L_p - l_e)^2 >= 4A).
template <typename T>
T w_of_le(const ModelParamsT<T>& p, const T& l_e) {
  using std::sqrt;
  const T s = p.L_p_m - l_e;
  T d = s * s - T(4) * p.A_m2;
  if (scalar_value(d) < 0.0) d = T(0);
  return sqrt(d);
}

/// l_v at rest (l_e = 0), eq. (4) with l_e = 0: the reference L_v of eq. (1).
template <typename T>
T rest_length_lv(const ModelParamsT<T>& p) {
  using std::sqrt;
  const T w0 = w_of_le(p, T(0));
  return (sqrt(w0 * w0 + T(8) * p.A_m2) + w0) / T(2);
}

/// Largest zipped length: electrodes fully zipped or the diamond a square.
template <typename T>
T max_zipped_length(const ModelParamsT<T>& p) {
  using std::sqrt;
  const T square = p.L_p_m - T(2) * sqrt(p.A_m2);
  return scalar_value(p.L_e_m) < scalar_value(square) ? p.L_e_m : square;
}

/// Stroke of one pouch at zipped length l_e, eq. (1).
template <typename T>
T stroke_of_le(const ModelParamsT<T>& p, const T& l_e) {
  return detail::from_w(p, w_of_le(p, l_e), rest_length_lv(p)).q;
}

/// Stroke of one pouch at full zip (upper end of the physical range).
template <typename T>
T full_zip_stroke(const ModelParamsT<T>& p) {
  return stroke_of_le(p, max_zipped_length(p));
}

/// Geometry of one pouch at stroke q (eq. 5 inverse, then eqs. 3-4), with dX/dq.
///
/// The root is found in double precision (safeguarded Newton in w, then bisection fallback);
/// for a Jet scalar one more Newton step in T carries the derivatives of w with respect to q
/// and to the parameters exactly (implicit function theorem).
/// Parameter values of a Jet-typed parameter set (identity for double).
template <typename T>
ModelParamsT<double> param_values(const ModelParamsT<T>& p) {
  return p.template map<double>([](const T& x) { return scalar_value(x); });
}

/// As w -> infinity the pouch goes flat and q(w) tends to L_v - L_p from above: strokes below
/// that cannot exist in any geometry. Requests below it are clamped just above it (the
/// geometry saturates) so that no solve fails; the simulator never gets there (rest stop).
inline double min_stroke_bound(const ModelParamsT<double>& p, double L_v) {
  return (L_v - p.L_p_m) * (1.0 - 1e-3);
}

/// Solves q(w) = q for w in double precision. q(w) is smooth and strictly decreasing on the
/// real line, so a safeguarded Newton iteration with a growing bracket always converges.
inline double solve_w_for_stroke(const ModelParamsT<double>& p, double q, double L_v,
                                 double w_start = std::numeric_limits<double>::quiet_NaN()) {
  const double scale = p.L_p_m;
  q = std::max(q, min_stroke_bound(p, L_v));
  double w = std::isfinite(w_start) ? w_start : w_of_le(p, 0.0);
  // Newton with a bracket learnt on the way: q(w) > q puts the root above w (q decreasing).
  double lo = -std::numeric_limits<double>::infinity();
  double hi = std::numeric_limits<double>::infinity();
  for (int it = 0; it < 200; ++it) {
    const auto g = detail::from_w(p, w, L_v);
    const double r = g.q - q;
    if (r > 0) lo = w; else hi = w;
    if (std::abs(r) <= 1e-15 * scale) break;
    double next = w - r / g.dq_dw;
    if (!(next > lo && next < hi)) {
      if (std::isfinite(lo) && std::isfinite(hi)) next = 0.5 * (lo + hi);
      else if (std::isfinite(lo)) next = w + std::max(w - lo, 1e-3 * scale);  // expand upward
      else next = w - std::max(hi - w, 1e-3 * scale);                          // expand downward
    }
    if (std::abs(next - w) <= 1e-16 * scale) { w = next; break; }
    w = next;
  }
  return w;
}

/// Geometry of one pouch at stroke q (eq. 5 inverse, then eqs. 3-4), with dX/dq.
///
/// The root is found in double precision; for a Jet scalar one more Newton step in T carries
/// the derivatives of w with respect to q and to the parameters exactly (implicit function
/// theorem), so Jacobians and identification gradients are exact.
///
/// `w_hint` (optional, in and out): a starting point for the solve, updated with the solution.
/// Successive calls at nearby strokes then converge in one or two Newton steps.
template <typename T>
PouchGeometry<T> pouch_geometry(const ModelParamsT<T>& p, const T& q, double* w_hint = nullptr) {
  const T L_v = rest_length_lv(p);
  const ModelParamsT<double> pd = param_values(p);
  const double q_floor = min_stroke_bound(pd, scalar_value(L_v));
  const T q_in = scalar_value(q) < q_floor ? T(q_floor) : q;
  const double w0 = solve_w_for_stroke(pd, scalar_value(q_in), scalar_value(L_v),
                                       w_hint ? *w_hint : std::numeric_limits<double>::quiet_NaN());
  if (w_hint) *w_hint = w0;
  T w = T(w0);
  {
    const auto g = detail::from_w(p, w, L_v);
    w = w - (g.q - q_in) / g.dq_dw;  // value unchanged to rounding; carries derivatives
  }
  const auto g = detail::from_w(p, w, L_v);
  PouchGeometry<T> o;
  o.w = w;
  o.s = g.s;
  o.l_e = g.l_e;
  o.l_v = g.l_v;
  o.l_h = g.l_h;
  o.dq_dw = g.dq_dw;
  // dX/dq = (dX/dw) / (dq/dw), with dl_v/dw = (1 + w/u)/2, dl_h/dw = (w/u - 1)/2,
  // dl_e/dw = -w/s. All finite, including at the square diamond (w = 0).
  o.dlv_dq = ((T(1) + w / g.u) / T(2)) / g.dq_dw;
  o.dlh_dq = ((w / g.u - T(1)) / T(2)) / g.dq_dw;
  o.dle_dq = (-w / g.s) / g.dq_dw;
  return o;
}

}  // namespace hasel::model
