// Geometry identities of eqs. (1)-(5) over the whole physical range, including both ends.
#include "hasel/model/geometry.hpp"

#include <ceres/jet.h>
#include <gtest/gtest.h>

#include <cmath>

#include "hasel/model/model_file.hpp"

namespace hasel::model {
namespace {

ModelParams electrode_limited() {
  ModelParams p = default_rig_params();
  p.A_m2 = 4e-6;  // 2 sqrt(A) = 4 mm < L_p - L_e: full zip when the electrodes are zipped
  return p;
}

class GeometryRange : public ::testing::TestWithParam<ModelParams> {};

TEST_P(GeometryRange, ConstraintsOfEq2HoldToRoundoff) {
  const ModelParams p = GetParam();
  const double le_max = max_zipped_length(p);
  for (int k = 0; k <= 400; ++k) {
    const double l_e = le_max * k / 400.0;
    const double q = stroke_of_le(p, l_e);
    const auto g = pouch_geometry(p, q);
    EXPECT_NEAR(g.l_v * g.l_h / 2.0, p.A_m2, 1e-12 * p.A_m2) << "l_e=" << l_e;
    const double s = p.L_p_m - g.l_e;
    EXPECT_NEAR(g.l_v * g.l_v + g.l_h * g.l_h, s * s, 1e-12 * s * s) << "l_e=" << l_e;
    // The inverse (eq. 5) returns the l_e we started from, to 1e-12 relative.
    EXPECT_NEAR(g.l_e, l_e, 1e-12 * p.L_p_m) << "l_e=" << l_e;
  }
}

TEST_P(GeometryRange, MatchesPrintedEqs3And4) {
  const ModelParams p = GetParam();
  const double le_max = max_zipped_length(p);
  for (int k = 0; k < 50; ++k) {
    const double l_e = le_max * k / 50.0;
    const double s = p.L_p_m - l_e;
    const double root = std::sqrt(std::pow(s, 4) / 4.0 - 4.0 * p.A_m2 * p.A_m2);
    const double lh = std::sqrt(s * s / 2.0 - root);  // eq. (3)
    const double lv = std::sqrt(s * s / 2.0 + root);  // eq. (4)
    const auto g = pouch_geometry(p, stroke_of_le(p, l_e));
    EXPECT_NEAR(g.l_v, lv, 1e-9 * lv);
    EXPECT_NEAR(g.l_h, lh, 1e-6 * lh);  // eq. (3) itself loses digits to cancellation
  }
}

TEST_P(GeometryRange, StrokeIsZeroAtRestAndMonotone) {
  const ModelParams p = GetParam();
  EXPECT_NEAR(stroke_of_le(p, 0.0), 0.0, 1e-15);
  double prev = -1;
  const double le_max = max_zipped_length(p);
  for (int k = 0; k <= 200; ++k) {
    const double q = stroke_of_le(p, le_max * k / 200.0);
    EXPECT_GT(q, prev);
    prev = q;
  }
}

TEST_P(GeometryRange, DerivativesAgreeWithFiniteDifferences) {
  const ModelParams p = GetParam();
  const double qmax = full_zip_stroke(p);
  const double h = 1e-9;
  for (int k = 1; k < 100; ++k) {
    const double q = qmax * k / 100.0;
    const auto g = pouch_geometry(p, q);
    const auto a = pouch_geometry(p, q + h), b = pouch_geometry(p, q - h);
    EXPECT_NEAR(g.dle_dq, (a.l_e - b.l_e) / (2 * h), 1e-5 * (1 + std::abs(g.dle_dq)));
    EXPECT_NEAR(g.dlv_dq, (a.l_v - b.l_v) / (2 * h), 1e-5 * (1 + std::abs(g.dlv_dq)));
    EXPECT_NEAR(g.dlh_dq, (a.l_h - b.l_h) / (2 * h), 1e-5 * (1 + std::abs(g.dlh_dq)));
    // l_e + l_v = L_v - q  =>  dl_e/dq + dl_v/dq = -1 exactly (eq. 1).
    EXPECT_NEAR(g.dle_dq + g.dlv_dq, -1.0, 1e-12);
  }
}

INSTANTIATE_TEST_SUITE_P(DefaultAndElectrodeLimited, GeometryRange,
                         ::testing::Values(default_rig_params(), electrode_limited()));

TEST(Geometry, SquareDiamondIsFiniteWithKnownLimits) {
  const ModelParams p = default_rig_params();  // square before the electrodes end
  ASSERT_LT(p.L_p_m - 2 * std::sqrt(p.A_m2), p.L_e_m);
  const auto g = pouch_geometry(p, full_zip_stroke(p));
  EXPECT_TRUE(std::isfinite(g.dlv_dq) && std::isfinite(g.dlh_dq) && std::isfinite(g.dle_dq));
  EXPECT_NEAR(g.dlv_dq, -1.0, 1e-6);  // the diamond becomes a square: dl_v/dq -> -1
  EXPECT_NEAR(g.dlh_dq, 1.0, 1e-6);   // dl_h/dq -> +1
  EXPECT_NEAR(g.dle_dq, 0.0, 1e-6);   // no further zipping
  EXPECT_NEAR(g.l_v, g.l_h, 1e-9);
}

TEST(Geometry, StaysFiniteOutsideThePhysicalRange) {
  const ModelParams p = default_rig_params();
  const double qmax = full_zip_stroke(p);
  for (double q : {-1e-2, -1e-4, -1e-6, qmax + 1e-6, qmax + 1e-4, 1.0}) {
    const auto g = pouch_geometry(p, q);
    EXPECT_TRUE(std::isfinite(g.l_e) && std::isfinite(g.l_v) && std::isfinite(g.dlv_dq)) << q;
  }
}

TEST(Geometry, JetDerivativeOfInverseIsExact) {
  using J = ceres::Jet<double, 1>;
  const ModelParams p = default_rig_params();
  const double q = 0.3 * full_zip_stroke(p);
  const auto gj = pouch_geometry(p.cast<J>(), J(q, 0));
  const auto gd = pouch_geometry(p, q);
  EXPECT_NEAR(gj.l_e.v[0], gd.dle_dq, 1e-10 * std::abs(gd.dle_dq));
  EXPECT_NEAR(gj.l_v.v[0], gd.dlv_dq, 1e-10 * std::abs(gd.dlv_dq));
}

}  // namespace
}  // namespace hasel::model
