// The model's stroke terms when the geometry is not estimated (A, L_p, L_e, w, t, N fixed).
//
// The pouch geometry (eq. 5 inverse, eqs. 3-4) and the capacitance (eqs. 9-11) then depend on
// the stroke alone, and on eps_r only as a factor (C_z and C_uz are both proportional to
// eps_r eps_0). So they need no Jet arithmetic in the coefficients: they are solved once in
// double with a Jet<1> in the pouch stroke qu, which gives each field X and dX/dqu, and lifted
// to the caller's scalar as X + dX/dqu (qu_T - qu) (value unchanged, derivative part by the
// chain rule). The spring-damper part (eqs. 6-7, 33) is then evaluated in T by
// HaselModelT::stroke_terms_from. The result equals HaselModelT::stroke_terms in value and in
// every derivative (tests/identify: IdentifyFixedGeometry*), at a fraction of the cost: the
// force fit caches the points of the measured strokes, the output error evaluates them at the
// simulated stroke.
#pragma once

#include <ceres/jet.h>

#include <algorithm>
#include <limits>
#include <vector>

#include "hasel/model/hasel_model.hpp"

namespace hasel::identify {

/// Geometry and capacitance of one pouch at stroke qu, with their qu-derivatives.
struct GeometryPoint {
  double qu = 0;
  double eps_r = 1;                       ///< the eps_r c was computed with
  model::PouchGeometry<double> g, dg;     ///< fields and d(field)/dqu
  model::PouchCapacitance<double> c, dc;  ///< fields and d(field)/dqu
};

/// Solves the geometry at qu (double, with a Jet<1> in qu). `w_hint` as pouch_geometry.
inline GeometryPoint geometry_point(const model::ModelParams& p, double qu,
                                    double* w_hint = nullptr) {
  using J1 = ceres::Jet<double, 1>;
  const model::ModelParamsT<J1> pj = p.cast<J1>();
  const J1 q(qu, 0);
  const auto g = model::pouch_geometry(pj, q, w_hint);
  const auto c = model::pouch_capacitance(pj, g);
  GeometryPoint o;
  o.qu = qu;
  o.eps_r = p.eps_r;
  auto split = [](const J1& x, double& v, double& d) {
    v = x.a;
    d = x.v[0];
  };
  split(g.w, o.g.w, o.dg.w);
  split(g.s, o.g.s, o.dg.s);
  split(g.l_e, o.g.l_e, o.dg.l_e);
  split(g.l_v, o.g.l_v, o.dg.l_v);
  split(g.l_h, o.g.l_h, o.dg.l_h);
  split(g.dle_dq, o.g.dle_dq, o.dg.dle_dq);
  split(g.dlv_dq, o.g.dlv_dq, o.dg.dlv_dq);
  split(g.dlh_dq, o.g.dlh_dq, o.dg.dlh_dq);
  split(g.dq_dw, o.g.dq_dw, o.dg.dq_dw);
  split(g.sin_a, o.g.sin_a, o.dg.sin_a);
  split(g.dsina_dq, o.g.dsina_dq, o.dg.dsina_dq);
  split(c.C, o.c.C, o.dc.C);
  split(c.C_z, o.c.C_z, o.dc.C_z);
  split(c.C_uz, o.c.C_uz, o.dc.C_uz);
  split(c.dC_dq, o.c.dC_dq, o.dc.dC_dq);
  return o;
}

/// The stroke terms of `mdl` at stack stroke q from a geometry point solved at the value of q
/// (geometry parameters of `mdl` must equal those the point was solved with; eps_r may be a
/// T-valued unknown).
template <typename T>
model::StrokeTerms<T> stroke_terms_at(const model::HaselModelT<T>& mdl, const T& q,
                                      const GeometryPoint& pt) {
  const T qu = q / mdl.params().n_pouches;
  const T dqu = qu - T(pt.qu);  // value 0: carries qu's derivatives
  auto lift = [&](double v, double d) { return T(v) + T(d) * dqu; };
  model::PouchGeometry<T> g;
  g.w = lift(pt.g.w, pt.dg.w);
  g.s = lift(pt.g.s, pt.dg.s);
  g.l_e = lift(pt.g.l_e, pt.dg.l_e);
  g.l_v = lift(pt.g.l_v, pt.dg.l_v);
  g.l_h = lift(pt.g.l_h, pt.dg.l_h);
  g.dle_dq = lift(pt.g.dle_dq, pt.dg.dle_dq);
  g.dlv_dq = lift(pt.g.dlv_dq, pt.dg.dlv_dq);
  g.dlh_dq = lift(pt.g.dlh_dq, pt.dg.dlh_dq);
  g.dq_dw = lift(pt.g.dq_dw, pt.dg.dq_dw);
  g.sin_a = lift(pt.g.sin_a, pt.dg.sin_a);
  g.dsina_dq = lift(pt.g.dsina_dq, pt.dg.dsina_dq);
  const T eps_scale = mdl.params().eps_r / T(pt.eps_r);  // value 1: C is proportional to eps_r
  model::PouchCapacitance<T> c;
  c.C = lift(pt.c.C, pt.dc.C) * eps_scale;
  c.C_z = lift(pt.c.C_z, pt.dc.C_z) * eps_scale;
  c.C_uz = lift(pt.c.C_uz, pt.dc.C_uz) * eps_scale;
  c.dC_dq = lift(pt.c.dC_dq, pt.dc.dC_dq) * eps_scale;
  return mdl.stroke_terms_from(qu, g, c);
}

/// Cubic Hermite table of a GeometryPoint's fields over the pouch stroke (values and
/// qu-derivatives at the knots, from geometry_point). It stands in for the geometry solve
/// inside the integrator's Newton iterations, which only need to converge: the step that
/// carries the derivatives, and the final value, use the exact point (quasi_static.hpp).
/// Interpolation error h^4 f''''/384 with h = range/cells (1e-10 relative or better at 2048
/// cells over the physical range).
class GeometryTable {
 public:
  GeometryTable(const model::ModelParams& p, int cells = 2048) : p_(p), cells_(cells) {
    const double qu_max = model::full_zip_stroke(p);
    lo_ = -0.02 * qu_max;
    hi_ = 1.02 * qu_max;
    h_ = (hi_ - lo_) / cells_;
    double hint = std::numeric_limits<double>::quiet_NaN();
    knots_.reserve(static_cast<std::size_t>(cells_) + 1);
    for (int k = 0; k <= cells_; ++k) knots_.push_back(geometry_point(p, lo_ + k * h_, &hint));
  }
  const model::ModelParams& params() const { return p_; }
  /// The interpolated point at qu (fields and their derivatives); false outside the table.
  bool lookup(double qu, GeometryPoint* out) const {
    if (!(qu >= lo_ && qu < hi_)) return false;
    const int c = std::min(static_cast<int>((qu - lo_) / h_), cells_ - 1);
    const GeometryPoint& a = knots_[static_cast<std::size_t>(c)];
    const GeometryPoint& b = knots_[static_cast<std::size_t>(c) + 1];
    const double s = (qu - (lo_ + c * h_)) / h_, u = 1 - s;
    // Hermite basis and its derivative (d/dqu = d/ds / h).
    const double h00 = (1 + 2 * s) * u * u, h10 = s * u * u * h_, h01 = s * s * (3 - 2 * s),
                 h11 = -s * s * u * h_;
    const double d00 = -6 * s * u / h_, d10 = u * (1 - 3 * s), d01 = 6 * s * u / h_,
                 d11 = s * (3 * s - 2);
    out->qu = qu;
    out->eps_r = a.eps_r;
    auto f = [&](double va, double da, double vb, double db, double& v, double& d) {
      v = h00 * va + h10 * da + h01 * vb + h11 * db;
      d = d00 * va + d10 * da + d01 * vb + d11 * db;
    };
#define HASEL_GT_FIELD(x, y) f(a.x.y, a.d##x.y, b.x.y, b.d##x.y, out->x.y, out->d##x.y)
    HASEL_GT_FIELD(g, w);
    HASEL_GT_FIELD(g, s);
    HASEL_GT_FIELD(g, l_e);
    HASEL_GT_FIELD(g, l_v);
    HASEL_GT_FIELD(g, l_h);
    HASEL_GT_FIELD(g, sin_a);
    HASEL_GT_FIELD(g, dle_dq);
    HASEL_GT_FIELD(g, dlv_dq);
    HASEL_GT_FIELD(g, dlh_dq);
    HASEL_GT_FIELD(g, dsina_dq);
    HASEL_GT_FIELD(g, dq_dw);
    HASEL_GT_FIELD(c, C);
    HASEL_GT_FIELD(c, C_z);
    HASEL_GT_FIELD(c, C_uz);
    HASEL_GT_FIELD(c, dC_dq);
#undef HASEL_GT_FIELD
    return true;
  }

 private:
  model::ModelParams p_;
  int cells_;
  double lo_ = 0, hi_ = 0, h_ = 1;
  std::vector<GeometryPoint> knots_;
};

/// Same, solving the point at the value of q (geometry parameters = those of `geometry`).
template <typename T>
model::StrokeTerms<T> stroke_terms_fixed_geometry(const model::HaselModelT<T>& mdl,
                                                  const model::ModelParams& geometry, const T& q,
                                                  double* w_hint = nullptr) {
  const double qv = model::scalar_value(q) / geometry.n_pouches;
  return stroke_terms_at(mdl, q, geometry_point(geometry, qv, w_hint));
}

}  // namespace hasel::identify
