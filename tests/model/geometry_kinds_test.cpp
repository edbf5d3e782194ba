// The invariants every cross-section (geometry.kind: the paper's diamond and the circular-arc
// Peano-HASEL lens) must satisfy: its own geometry identities, a monotone stroke, exact
// derivatives, C(q) > 0 with dC/dq > 0, the energy balance (15) and passivity, and a monotone
// static curve. The diamond's eqs. (3)-(4) have their own tests in geometry_test.cpp.
#include <ceres/jet.h>
#include <gtest/gtest.h>

#include <cmath>
#include <string>

#include "hasel/model/capacitance.hpp"
#include "hasel/model/geometry.hpp"
#include "hasel/model/hasel_model.hpp"
#include "hasel/model/model_file.hpp"

namespace hasel::model {
namespace {

/// The default rig with the given cross-section, its rest lengths and the load-carrying spring
/// set as default_rig_params() sets them for the diamond.
ModelParams rig(GeometryKind kind) {
  ModelParams p = default_rig_params();
  p.kind = kind;
  const auto g0 = pouch_geometry(p, 0.0);
  p.v.phi0_m = rest_length_lv(p);
  p.h.phi0_m = g0.l_h;
  p.v.phi1_m_per_kg = -0.9 * p.g_m_per_s2 / (p.v.theta0_N_per_m * -g0.dlv_dq);
  validate(p, "rig");
  return p;
}

std::string kind_name(const ::testing::TestParamInfo<GeometryKind>& i) {
  return i.param == GeometryKind::kArc ? "Arc" : "Diamond";
}

class GeometryKinds : public ::testing::TestWithParam<GeometryKind> {};

/// Lens between two mirrored circular arcs with chord c and total thickness h: area and the
/// length of one arc, from elementary circle geometry (independent of geometry.hpp).
void lens_from_chord_and_thickness(double c, double h, double* area, double* arc_len) {
  const double sag = h / 2;
  const double R = (c * c / 4 + sag * sag) / (2 * sag);
  const double half = 2 * std::atan(h / c);  // half the central angle: tan(alpha/2) = sag/(c/2)
  const double segment = R * R * half - (R - sag) * (c / 2);
  *area = 2 * segment;
  *arc_len = 2 * R * half;
}

TEST_P(GeometryKinds, AreaAndFilmLengthAreConservedOverTheRange) {
  const ModelParams p = rig(GetParam());
  const double le_max = max_zipped_length(p);
  for (int k = 0; k <= 200; ++k) {
    const double l_e = le_max * k / 200.0;
    const auto g = pouch_geometry(p, stroke_of_le(p, l_e));
    EXPECT_NEAR(g.l_e, l_e, 1e-12 * p.L_p_m) << "l_e=" << l_e;
    const double s = p.L_p_m - g.l_e;
    double area, film;
    if (GetParam() == GeometryKind::kArc) {
      lens_from_chord_and_thickness(g.l_v, g.l_h, &area, &film);
      EXPECT_NEAR(std::sin(2 * std::atan(g.l_h / g.l_v)), g.sin_a, 1e-12) << "l_e=" << l_e;
    } else {
      area = g.l_v * g.l_h / 2;
      film = std::sqrt(g.l_v * g.l_v + g.l_h * g.l_h);
      EXPECT_NEAR(g.sin_a, g.l_h / s, 1e-12);
    }
    EXPECT_NEAR(area, p.A_m2, 1e-9 * p.A_m2) << "l_e=" << l_e;
    EXPECT_NEAR(film, s, 1e-9 * s) << "l_e=" << l_e;
  }
}

TEST_P(GeometryKinds, StrokeIsZeroAtRestMonotoneAndFiniteOutside) {
  const ModelParams p = rig(GetParam());
  EXPECT_NEAR(stroke_of_le(p, 0.0), 0.0, 1e-15);
  const double le_max = max_zipped_length(p);
  double prev = -1;
  for (int k = 0; k <= 200; ++k) {
    const double q = stroke_of_le(p, le_max * k / 200.0);
    EXPECT_GT(q, prev);
    prev = q;
  }
  const double qmax = full_zip_stroke(p);
  for (double q : {-1e-2, -1e-4, -1e-6, qmax + 1e-6, qmax + 1e-4, 1.0}) {
    const auto g = pouch_geometry(p, q);
    EXPECT_TRUE(std::isfinite(g.l_e) && std::isfinite(g.l_v) && std::isfinite(g.dlv_dq) &&
                std::isfinite(g.dsina_dq))
        << q;
  }
}

TEST_P(GeometryKinds, DerivativesAgreeWithFiniteDifferencesAndJets) {
  using J = ceres::Jet<double, 2>;
  const ModelParams p = rig(GetParam());
  const double qmax = full_zip_stroke(p);
  const double h = 1e-9;
  for (int k = 1; k < 40; ++k) {
    const double q = qmax * k / 40.0;
    const auto g = pouch_geometry(p, q);
    const auto a = pouch_geometry(p, q + h), b = pouch_geometry(p, q - h);
    EXPECT_NEAR(g.dlv_dq, (a.l_v - b.l_v) / (2 * h), 1e-5 * (std::abs(g.dlv_dq) + 1e-3));
    EXPECT_NEAR(g.dlh_dq, (a.l_h - b.l_h) / (2 * h), 1e-5 * (std::abs(g.dlh_dq) + 1e-3));
    EXPECT_NEAR(g.dle_dq, (a.l_e - b.l_e) / (2 * h), 1e-5 * (std::abs(g.dle_dq) + 1e-3));
    EXPECT_NEAR(g.dsina_dq, (a.sin_a - b.sin_a) / (2 * h), 1e-5 * (std::abs(g.dsina_dq) + 1e-1));
    // Jets: in q (lane 0) and in A (lane 1, implicit function theorem through the solve).
    ModelParamsT<J> pj = p.cast<J>();
    pj.A_m2.v[1] = 1;
    const auto gj = pouch_geometry(pj, J(q, 0));
    EXPECT_NEAR(gj.l_v.v[0], g.dlv_dq, 1e-9 * std::abs(g.dlv_dq) + 1e-12);
    EXPECT_NEAR(gj.l_e.v[0], g.dle_dq, 1e-9 * std::abs(g.dle_dq) + 1e-12);
    const double hA = 1e-6 * p.A_m2;
    ModelParams pa = p, pb = p;
    pa.A_m2 += hA;
    pb.A_m2 -= hA;
    const double fdA = (pouch_geometry(pa, q).l_v - pouch_geometry(pb, q).l_v) / (2 * hA);
    EXPECT_NEAR(gj.l_v.v[1], fdA, 1e-5 * std::abs(fdA) + 1e-3);
  }
}

TEST_P(GeometryKinds, CapacitanceIsPositiveAndRisesWithStroke) {
  const ModelParams p = rig(GetParam());
  const double qmax = full_zip_stroke(p);
  const double h = 1e-9;
  for (int k = 0; k <= 50; ++k) {
    const double q = qmax * k / 50.0;
    const auto c = pouch_capacitance(p, pouch_geometry(p, q));
    EXPECT_GT(c.C, 0.0);
    EXPECT_GT(c.dC_dq, 0.0);  // zipping raises C: the electrostatic force contracts
    if (k > 0 && k < 50) {
      const double fd = (pouch_capacitance(p, pouch_geometry(p, q + h)).C -
                         pouch_capacitance(p, pouch_geometry(p, q - h)).C) /
                        (2 * h);
      EXPECT_NEAR(c.dC_dq, fd, 1e-5 * std::abs(fd));
    }
  }
}

TEST_P(GeometryKinds, PowerBalanceOfEq15AndPassivity) {
  const ModelParams p = rig(GetParam());
  for (double mass : {0.1, 0.2, 0.3}) {
    const HaselModel m(p, mass);
    const double qmax = m.full_zip_stroke();
    for (double f : {0.05, 0.3, 0.6, 0.9})
      for (double pm : {-0.01, 0.0, 0.004})
        for (double Q : {0.0, 1e-6, 4e-6})
          for (double V : {0.0, 3000.0, 7000.0}) {
            const State x{f * qmax, pm, Q};
            const auto e = m.gradient(x);
            const auto d = m.dynamics(x, V);
            const double dH = e.q * d.q + e.p * d.p + e.Q * d.Q;
            const double i = m.terminal_current(x, V);
            const double b = m.stroke_terms(x.q).b;
            const double rhs = V * i - b * d.q * d.q - p.r_ohm * i * i;
            EXPECT_NEAR(dH, rhs, 1e-9 * (std::abs(V * i) + std::abs(rhs) + 1e-9));
            // Gradient of H against central differences in q.
            const double hq = 1e-9;
            const double fd =
                (m.hamiltonian({x.q + hq, x.p, x.Q}) - m.hamiltonian({x.q - hq, x.p, x.Q})) /
                (2 * hq);
            EXPECT_NEAR(e.q, fd, 1e-5 * (std::abs(fd) + 1e-3));
          }
    for (int k = 0; k <= 20; ++k) EXPECT_GE(m.stroke_terms(qmax * k / 20.0).b, 0.0);
    EXPECT_GE(m.gradient(State{0, 0, 0}).q, 0.0) << "mass " << mass;  // rest at 0 V
  }
}

TEST_P(GeometryKinds, StaticCurveIsMonotoneAndAnEquilibrium) {
  const ModelParams p = rig(GetParam());
  const HaselModel m(p, 0.2);
  const double qmax = m.full_zip_stroke();
  double prev = 0;
  for (int k = 1; k < 100; ++k) {
    const double q = qmax * k / 100.0;
    const double V2 = m.static_voltage_squared(q);
    ASSERT_GT(V2, 0.0) << q;
    EXPECT_GT(V2, prev) << "the static stroke must rise with the voltage at q = " << q;
    prev = V2;
    // At Q = C V, p = 0 the net force vanishes.
    const double C = m.capacitance(q);
    const auto e = m.gradient(State{q, 0, C * std::sqrt(V2)});
    EXPECT_NEAR(e.q, 0.0, 1e-9 * p.n_pouches * 0.2 * p.g_m_per_s2) << q;
  }
}

INSTANTIATE_TEST_SUITE_P(DiamondAndArc, GeometryKinds,
                         ::testing::Values(GeometryKind::kDiamond, GeometryKind::kArc), kind_name);

TEST(GeometryArc, CircleIsTheZipLimitWithFiniteDerivatives) {
  ModelParams p = rig(GeometryKind::kArc);
  p.L_e_m = p.L_p_m;  // electrodes long enough: zipping stops at the circle
  const double le_max = max_zipped_length(p);
  EXPECT_NEAR(le_max, p.L_p_m - std::sqrt(M_PI * p.A_m2), 1e-15);
  const auto g = pouch_geometry(p, full_zip_stroke(p));
  EXPECT_NEAR(g.w, M_PI / 2, 1e-6);
  EXPECT_NEAR(g.l_v, g.l_h, 1e-7);  // a circle: chord = thickness = diameter
  EXPECT_TRUE(std::isfinite(g.dlv_dq) && std::isfinite(g.dlh_dq));
  EXPECT_NEAR(g.dle_dq, 0.0, 1e-5);  // no further zipping
}

TEST(GeometryArc, ModelFileSelectsTheKindAndNamesAnUnknownOne) {
  nlohmann::json j =
      to_json(ModelFile{rig(GeometryKind::kArc), "arc", nlohmann::json::array(), ""});
  EXPECT_EQ(j["geometry"]["kind"], "arc");
  EXPECT_EQ(parse_model(j, "a.json").params.kind, GeometryKind::kArc);
  j["geometry"]["kind"] = "diamond";
  EXPECT_EQ(parse_model(j, "a.json").params.kind, GeometryKind::kDiamond);
  j["geometry"]["kind"] = "ellipse";
  try {
    parse_model(j, "a.json");
    ADD_FAILURE() << "unknown kind accepted";
  } catch (const ModelFileError& e) {
    const std::string w = e.what();
    EXPECT_NE(w.find("a.json"), std::string::npos) << w;
    EXPECT_NE(w.find("geometry.kind"), std::string::npos) << w;
    EXPECT_NE(w.find("ellipse"), std::string::npos) << w;
  }
  j["geometry"]["kind"] = 3;
  EXPECT_THROW(parse_model(j, "a.json"), ModelFileError);
  // A lens needs pi A < L_p^2.
  j["geometry"]["kind"] = "arc";
  j["geometry"]["A_m2"] =
      j["geometry"]["L_p_m"].get<double>() * j["geometry"]["L_p_m"].get<double>() / 3.0;
  try {
    parse_model(j, "a.json");
    ADD_FAILURE() << "too large an area accepted";
  } catch (const ModelFileError& e) {
    EXPECT_NE(std::string(e.what()).find("geometry.A_m2"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace hasel::model
