// Capacitance, eqs. (9)-(11): closed form of (10) against quadrature, dC/dq against FD.
#include "hasel/model/capacitance.hpp"

#include <gtest/gtest.h>

#include <cmath>

#include "hasel/model/model_file.hpp"

namespace hasel::model {
namespace {

// Composite Simpson quadrature of eq. (10) as printed, with tan(alpha) = l_h / l_v.
double c_uz_quadrature(const ModelParams& p, const PouchGeometry<double>& g) {
  const double eps = p.eps_r * p.eps_0_F_per_m;
  const double alpha = std::atan(g.l_h / g.l_v);
  const double X = (p.L_e_m - g.l_e) * std::cos(alpha);
  auto f = [&](double x) {
    return eps * p.w_m * std::tan(alpha) / (2 * p.t_m + 2 * x * std::tan(alpha));
  };
  const int n = 20000;
  const double h = X / n;
  double s = f(0) + f(X);
  for (int k = 1; k < n; ++k) s += (k % 2 ? 4 : 2) * f(k * h);
  return s * h / 3.0;
}

TEST(Capacitance, ClosedFormOfEq10MatchesQuadrature) {
  const ModelParams p = default_rig_params();
  const double qmax = full_zip_stroke(p);
  for (int k = 0; k <= 20; ++k) {
    const auto g = pouch_geometry(p, qmax * k / 20.0);
    const auto c = pouch_capacitance(p, g);
    const double quad = c_uz_quadrature(p, g);
    EXPECT_NEAR(c.C_uz, quad, 1e-9 * quad) << "k=" << k;
    EXPECT_NEAR(c.C, c.C_z + c.C_uz, 1e-20);                                    // eq. (11)
    const double cz = p.eps_r * p.eps_0_F_per_m * p.w_m * g.l_e / (2 * p.t_m);  // eq. (9)
    EXPECT_NEAR(c.C_z, cz, 1e-12 * (cz + 1e-30));
  }
}

TEST(Capacitance, DerivativeMatchesFiniteDifferencesAndIsPositive) {
  const ModelParams p = default_rig_params();
  const double qmax = full_zip_stroke(p);
  const double h = 1e-9;
  for (int k = 1; k < 50; ++k) {
    const double q = qmax * k / 50.0;
    const auto c = pouch_capacitance(p, pouch_geometry(p, q));
    const double fd = (pouch_capacitance(p, pouch_geometry(p, q + h)).C -
                       pouch_capacitance(p, pouch_geometry(p, q - h)).C) /
                      (2 * h);
    EXPECT_NEAR(c.dC_dq, fd, 1e-5 * std::abs(fd));
    EXPECT_GT(c.dC_dq, 0.0);  // zipping raises C: the electrostatic force contracts
  }
}

}  // namespace
}  // namespace hasel::model
