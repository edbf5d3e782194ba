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
//
// Circular-arc cross-section (GeometryKind::kArc, model file geometry.kind = "arc"; the
// Peano-HASEL model of Kellaris et al., Sci. Robot. 2018 / PNAS 2019): each of the two films'
// unzipped length s = L_p - l_e is a circular arc of half-angle alpha (radius R = s/(2 alpha)),
// the two arcs mirror each other about their common chord, and the fluid fills the lens between
// them (area A, constant). Then
//   A   = s^2 f(alpha),  f(alpha) = (alpha - sin(alpha) cos(alpha)) / (2 alpha^2)
//   l_v = s sin(alpha)/alpha        (the chord, along the stack: the role of the diagonal l_v)
//   l_h = s (1 - cos(alpha))/alpha  (the lens thickness: the role of l_h)
// and eq. (1) is unchanged: q = L_v - (l_e + l_v). f increases on (0, pi/2] (a circle has the
// largest area for its perimeter), so zipping stops at the circle, s = sqrt(pi A), or at the
// electrode's end: l_e,max = min(L_e, L_p - sqrt(pi A)). The internal coordinate is w = alpha;
// q(alpha) = L_v - L_p + s (1 - sin(alpha)/alpha) is strictly increasing on (0, 0.9 pi] (checked
// on a grid by tests/model), and dq/dalpha stays positive at the circle where dl_e/dq -> 0.
// Strokes outside q(alpha_min) .. q(alpha_max) (alpha in [0.01, 0.9 pi]) saturate, as the
// diamond's do below L_v - L_p. The angle between a film and the chord at the zipping front
// (sin_a below, used by eq. 10) is alpha itself; for the diamond it is atan(l_h / l_v).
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
  T w;         ///< internal coordinate: l_v - l_h (diamond), alpha (arc)   [m] / [rad]
  T s;         ///< unzipped film length L_p - l_e                           [m]
  T l_e;       ///< zipped electrode length                                  [m]
  T l_v;       ///< vertical diagonal of the diamond (arc: the chord)        [m]
  T l_h;       ///< horizontal diagonal of the diamond (arc: lens thickness) [m]
  T sin_a;     ///< sine of the film's angle to the chord at the zipping front [-]
  T dle_dq;    ///< dl_e/dq                                                  [-]
  T dlv_dq;    ///< dl_v/dq                                                  [-]
  T dlh_dq;    ///< dl_h/dq                                                  [-]
  T dsina_dq;  ///< d sin_a / dq                                           [1/m]
  T dq_dw;     ///< dq/dw (diamond: always negative; arc: always positive)
};

namespace detail {

/// Everything at one value of the internal coordinate, with d/dw.
template <typename T>
struct FromW {
  T s, l_e, l_v, l_h, sin_a, q;
  T ds_dw, dlv_dw, dlh_dw, dsina_dw, dq_dw;
};

template <typename T>
FromW<T> from_w_diamond(const ModelParamsT<T>& p, const T& w, const T& L_v) {
  using std::sqrt;
  FromW<T> o;
  o.s = sqrt(w * w + T(4) * p.A_m2);
  const T u = sqrt(w * w + T(8) * p.A_m2);
  o.l_v = (u + w) / T(2);
  o.l_h = (u - w) / T(2);
  o.l_e = p.L_p_m - o.s;
  o.q = L_v - (o.l_e + o.l_v);
  o.ds_dw = w / o.s;
  o.dlv_dw = (T(1) + w / u) / T(2);
  o.dlh_dw = (w / u - T(1)) / T(2);
  o.dq_dw = o.ds_dw - o.dlv_dw;  // = w/s - (1 + w/u)/2 < 0
  o.sin_a = o.l_h / o.s;
  o.dsina_dw = (o.dlh_dw * o.s - o.l_h * o.ds_dw) / (o.s * o.s);
  return o;
}

/// f(alpha) = (alpha - sin cos) / (2 alpha^2) of the arc (lens area / s^2) and f'.
template <typename T>
void arc_area_factor(const T& a, T* f, T* df) {
  using std::cos;
  using std::sin;
  const T sa = sin(a), ca = cos(a);
  *f = (a - sa * ca) / (T(2) * a * a);
  *df = ca * (sa - a * ca) / (a * a * a);
}

template <typename T>
FromW<T> from_w_arc(const ModelParamsT<T>& p, const T& a, const T& L_v) {
  using std::cos;
  using std::sin;
  using std::sqrt;
  FromW<T> o;
  T f, df;
  arc_area_factor(a, &f, &df);
  const T sa = sin(a), ca = cos(a);
  o.s = sqrt(p.A_m2 / f);
  o.l_e = p.L_p_m - o.s;
  const T sinc = sa / a, versc = (T(1) - ca) / a;
  o.l_v = o.s * sinc;
  o.l_h = o.s * versc;
  o.q = L_v - (o.l_e + o.l_v);
  o.ds_dw = -o.s * df / (T(2) * f);
  const T dsinc = (a * ca - sa) / (a * a);
  const T dversc = (a * sa - (T(1) - ca)) / (a * a);
  o.dlv_dw = o.ds_dw * sinc + o.s * dsinc;
  o.dlh_dw = o.ds_dw * versc + o.s * dversc;
  o.dq_dw = o.ds_dw - o.dlv_dw;  // = ds (1 - sinc) - s dsinc > 0
  o.sin_a = sa;
  o.dsina_dw = ca;
  return o;
}

template <typename T>
FromW<T> from_w(const ModelParamsT<T>& p, const T& w, const T& L_v) {
  return p.kind == GeometryKind::kArc ? from_w_arc(p, w, L_v) : from_w_diamond(p, w, L_v);
}

/// Range of the arc's half-angle over which its geometry is solved.
constexpr double kArcAlphaMin = 0.01;
constexpr double kArcAlphaMax = 0.9 * 3.14159265358979323846;
constexpr double kHalfPi = 1.57079632679489661923;

/// The arc's half-angle for an unzipped length s: f(alpha) = A/s^2 on (0, pi/2] (double),
/// clamped to [kArcAlphaMin, pi/2].
inline double arc_alpha_of_s(double A, double s) {
  const double target = A / (s * s);
  double lo = kArcAlphaMin, hi = kHalfPi;
  double f, df;
  arc_area_factor(lo, &f, &df);
  if (target <= f) return lo;
  if (target >= 1.0 / 3.14159265358979323846) return hi;
  double a = 0.5 * (lo + hi);
  for (int it = 0; it < 200; ++it) {
    arc_area_factor(a, &f, &df);
    const double r = f - target;
    if (r < 0)
      lo = a;
    else
      hi = a;
    if (std::abs(r) <= 1e-16 * target) break;
    double next = df > 0 ? a - r / df : 0.5 * (lo + hi);
    if (!(next > lo && next < hi)) next = 0.5 * (lo + hi);
    if (std::abs(next - a) <= 1e-16) {
      a = next;
      break;
    }
    a = next;
  }
  return a;
}

}  // namespace detail

/// w at a given zipped length l_e (any l_e with (L_p - l_e)^2 >= 4A, diamond; >= pi A, arc).
template <typename T>
T w_of_le(const ModelParamsT<T>& p, const T& l_e) {
  using std::sqrt;
  const T s = p.L_p_m - l_e;
  if (p.kind == GeometryKind::kArc) {
    // Root of s^2 f(alpha) = A in double; one Newton step in T carries the derivatives.
    T a = T(detail::arc_alpha_of_s(scalar_value(p.A_m2), scalar_value(s)));
    T f, df;
    detail::arc_area_factor(a, &f, &df);
    if (scalar_value(df) > 0) a = a - (s * s * f - p.A_m2) / (s * s * df);
    return a;
  }
  T d = s * s - T(4) * p.A_m2;
  if (scalar_value(d) < 0.0) d = T(0);
  return sqrt(d);
}

/// l_v at rest (l_e = 0), eq. (4) with l_e = 0: the reference L_v of eq. (1).
template <typename T>
T rest_length_lv(const ModelParamsT<T>& p) {
  using std::sin;
  using std::sqrt;
  const T w0 = w_of_le(p, T(0));
  if (p.kind == GeometryKind::kArc) return p.L_p_m * sin(w0) / w0;
  return (sqrt(w0 * w0 + T(8) * p.A_m2) + w0) / T(2);
}

/// Largest zipped length: electrodes fully zipped, or the diamond a square (the arcs a circle).
template <typename T>
T max_zipped_length(const ModelParamsT<T>& p) {
  using std::sqrt;
  const T limit = p.kind == GeometryKind::kArc ? p.L_p_m - sqrt(T(3.14159265358979323846) * p.A_m2)
                                               : p.L_p_m - T(2) * sqrt(p.A_m2);
  return scalar_value(p.L_e_m) < scalar_value(limit) ? p.L_e_m : limit;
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

/// Parameter values of a Jet-typed parameter set (identity for double).
template <typename T>
ModelParamsT<double> param_values(const ModelParamsT<T>& p) {
  return p.template map<double>([](const T& x) { return scalar_value(x); });
}

/// As w -> infinity the pouch goes flat and q(w) tends to L_v - L_p from above: strokes below
/// that cannot exist in any geometry. Requests below it are clamped just above it (the
/// geometry saturates) so that no solve fails; the simulator never gets there (rest stop).
/// (Arc: the stroke at alpha = kArcAlphaMin, near the same flat limit.)
inline double min_stroke_bound(const ModelParamsT<double>& p, double L_v) {
  if (p.kind == GeometryKind::kArc) return detail::from_w_arc(p, detail::kArcAlphaMin, L_v).q;
  return (L_v - p.L_p_m) * (1.0 - 1e-3);
}

/// Largest stroke the solve accepts (arc: at alpha = kArcAlphaMax, far beyond full zip;
/// diamond: none, its q(w) is monotone on the whole line).
inline double max_stroke_bound(const ModelParamsT<double>& p, double L_v) {
  if (p.kind == GeometryKind::kArc) return detail::from_w_arc(p, detail::kArcAlphaMax, L_v).q;
  return std::numeric_limits<double>::infinity();
}

/// Solves q(w) = q for w in double precision. q(w) is smooth and strictly monotone (decreasing
/// for the diamond on the real line, increasing for the arc on its alpha range), so a
/// safeguarded Newton iteration with a growing bracket always converges.
inline double solve_w_for_stroke(const ModelParamsT<double>& p, double q, double L_v,
                                 double w_start = std::numeric_limits<double>::quiet_NaN()) {
  const double scale = p.L_p_m;
  const bool arc = p.kind == GeometryKind::kArc;
  q = std::max(q, min_stroke_bound(p, L_v));
  q = std::min(q, max_stroke_bound(p, L_v));
  double w = std::isfinite(w_start) ? w_start : w_of_le(p, 0.0);
  // Newton with a bracket learnt on the way: for the diamond q(w) > q puts the root above w
  // (q decreasing), for the arc below it (q increasing).
  double lo = arc ? detail::kArcAlphaMin : -std::numeric_limits<double>::infinity();
  double hi = arc ? detail::kArcAlphaMax : std::numeric_limits<double>::infinity();
  if (arc) w = std::clamp(w, lo, hi);
  for (int it = 0; it < 200; ++it) {
    const auto g = detail::from_w(p, w, L_v);
    const double r = g.q - q;
    if ((r > 0) != arc)
      lo = w;
    else
      hi = w;
    if (std::abs(r) <= 1e-15 * scale) break;
    double next = w - r / g.dq_dw;
    if (!(next > lo && next < hi)) {
      if (std::isfinite(lo) && std::isfinite(hi))
        next = 0.5 * (lo + hi);
      else if (std::isfinite(lo))
        next = w + std::max(w - lo, 1e-3 * scale);  // expand upward
      else
        next = w - std::max(hi - w, 1e-3 * scale);  // expand downward
    }
    if (std::abs(next - w) <= 1e-16 * (arc ? 1.0 : scale)) {
      w = next;
      break;
    }
    w = next;
  }
  return w;
}

/// Geometry of one pouch at stroke q (eq. 5 inverse, then eqs. 3-4 or the arc's), with dX/dq.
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
  const double q_ceil = max_stroke_bound(pd, scalar_value(L_v));
  const T q_in = scalar_value(q) < q_floor ? T(q_floor) : scalar_value(q) > q_ceil ? T(q_ceil) : q;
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
  o.sin_a = g.sin_a;
  o.dq_dw = g.dq_dw;
  // dX/dq = (dX/dw) / (dq/dw). All finite, including at the square diamond (w = 0) and at the
  // circle (alpha = pi/2), where dl_e/dq -> 0.
  o.dlv_dq = g.dlv_dw / g.dq_dw;
  o.dlh_dq = g.dlh_dw / g.dq_dw;
  o.dle_dq = -g.ds_dw / g.dq_dw;
  o.dsina_dq = g.dsina_dw / g.dq_dw;
  return o;
}

}  // namespace hasel::model
