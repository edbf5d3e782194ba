// Stage "locate", part 2: residual tests of one record's stroke residual (Ljung-Box, cross-
// correlation with V and dV/dt, drift in holds, loop area against V) and of the current residual.
#include <algorithm>
#include <cmath>
#include <numeric>

#include "hasel/discrepancy/diagnose.hpp"

namespace hasel::discrepancy {

ResidualTests residual_tests(const std::vector<double>& t, const std::vector<double>& v,
                             const std::vector<double>& rq, const std::vector<double>& ri,
                             const std::vector<std::uint8_t>& valid, double sigma_q,
                             const std::vector<int>& regime) {
  ResidualTests o;
  const std::size_t n = rq.size();
  if (n < 30) return o;
  const double dt = (t.back() - t.front()) / static_cast<double>(n - 1);
  std::vector<double> r(n);
  double mean = 0, cnt = 0;
  for (std::size_t j = 0; j < n; ++j)
    if (valid[j]) {
      mean += rq[j];
      cnt += 1;
    }
  mean /= std::max(1.0, cnt);
  for (std::size_t j = 0; j < n; ++j) r[j] = valid[j] ? rq[j] - mean : 0.0;
  double c0 = 0;
  for (double x : r) c0 += x * x;
  const int L = o.ljung_box_lags;
  double Q = 0, rho2 = 0;
  for (int k = 1; k <= L && static_cast<std::size_t>(k) < n; ++k) {
    double ck = 0;
    for (std::size_t j = static_cast<std::size_t>(k); j < n; ++j)
      ck += r[j] * r[j - static_cast<std::size_t>(k)];
    const double rho = c0 > 0 ? ck / c0 : 0;
    Q += rho * rho / static_cast<double>(n - static_cast<std::size_t>(k));
    rho2 += rho * rho;
  }
  o.ljung_box_rho_rms = std::sqrt(rho2 / L);
  Q *= static_cast<double>(n) * static_cast<double>(n + 2);
  o.ljung_box_Q = Q;
  o.ljung_box_z = (Q - L) / std::sqrt(2.0 * L);
  // Cross-correlations with V and dV/dt.
  std::vector<double> vd(n, 0.0);
  for (std::size_t j = 1; j + 1 < n; ++j) vd[j] = (v[j + 1] - v[j - 1]) / (2 * dt);
  auto corr = [&](const std::vector<double>& a, const std::vector<double>& x, long lag) {
    double ma = 0, mx = 0, c = 0;
    for (std::size_t j = 0; j < n; ++j) {
      const long jj = static_cast<long>(j) - lag;
      if (jj < 0 || jj >= static_cast<long>(n) || !valid[j]) continue;
      ma += a[j];
      mx += x[static_cast<std::size_t>(jj)];
      c += 1;
    }
    if (c < 10) return 0.0;
    ma /= c;
    mx /= c;
    double sab = 0, saa = 0, sxx = 0;
    for (std::size_t j = 0; j < n; ++j) {
      const long jj = static_cast<long>(j) - lag;
      if (jj < 0 || jj >= static_cast<long>(n) || !valid[j]) continue;
      const double da = a[j] - ma, dx = x[static_cast<std::size_t>(jj)] - mx;
      sab += da * dx;
      saa += da * da;
      sxx += dx * dx;
    }
    return saa > 0 && sxx > 0 ? sab / std::sqrt(saa * sxx) : 0.0;
  };
  o.corr_V = corr(r, v, 0);
  o.corr_dVdt = corr(r, vd, 0);
  const long maxlag = static_cast<long>(std::lround(0.2 / dt));
  for (long lag = -maxlag; lag <= maxlag; lag += std::max<long>(1, maxlag / 20)) {
    const double cv = corr(r, v, lag), cd = corr(r, vd, lag);
    if (std::abs(cv) > std::abs(o.corr_V_max)) {
      o.corr_V_max = cv;
      o.lag_V_s = lag * dt;
    }
    if (std::abs(cd) > std::abs(o.corr_dVdt_max)) {
      o.corr_dVdt_max = cd;
      o.lag_dVdt_s = lag * dt;
    }
  }
  if (!ri.empty()) {
    std::vector<std::uint8_t> all(n, 1);
    std::vector<double> rim(ri);
    const double m = std::accumulate(ri.begin(), ri.end(), 0.0) / static_cast<double>(n);
    for (double& x : rim) x -= m;
    double sab = 0, saa = 0, sxx = 0,
           mv = std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(n);
    for (std::size_t j = 0; j < n; ++j) {
      sab += rim[j] * (v[j] - mv);
      saa += rim[j] * rim[j];
      sxx += (v[j] - mv) * (v[j] - mv);
    }
    o.corr_i_V = saa > 0 && sxx > 0 ? sab / std::sqrt(saa * sxx) : 0.0;
  }
  // Drift during holds: least-squares slope of the residual over each hold (> 0.5 s; the first
  // 0.2 s after the edge left out).
  double sum_abs = 0, sum_sig = 0, sum_z2 = 0;
  int holds = 0;
  for (std::size_t a = 0; a < n;) {
    std::size_t b = a;
    while (b < n && regime[b] == regime[a]) ++b;
    const bool hold = regime[a] == 3 || regime[a] == 4;
    const std::size_t skip = static_cast<std::size_t>(std::lround(0.2 / dt));
    if (hold && (b - a) * dt > 0.5 && b - a > skip + 10) {
      double st = 0, sr = 0, stt = 0, str = 0, c = 0;
      for (std::size_t j = a + skip; j < b; ++j) {
        if (!valid[j]) continue;
        st += t[j];
        sr += rq[j];
        stt += t[j] * t[j];
        str += t[j] * rq[j];
        c += 1;
      }
      const double den = c * stt - st * st;
      if (c > 10 && den > 0) {
        const double slope = (c * str - st * sr) / den;
        // Standard deviation of the slope for white noise: sigma / sqrt(sum (t - mean t)^2).
        const double z = slope * std::sqrt(den / c) / std::max(sigma_q, 1e-300);
        sum_z2 += z * z;
        sum_abs += std::abs(slope);
        sum_sig += std::abs(slope) * (b - a - skip) * dt / std::max(sigma_q, 1e-300);
        ++holds;
      }
    }
    a = b;
  }
  if (holds > 0) {
    o.hold_drift_m_per_s = sum_abs / holds;
    o.hold_drift_sigma = sum_sig / holds;
    o.hold_drift_z = (sum_z2 - holds) / std::sqrt(2.0 * holds);
  }
  // Loop area of residual vs V: closed integral of r dV (trapezoid), normalised by the bounding
  // box, and in units of its standard deviation for white noise, sigma sqrt(sum dV_j^2).
  double area = 0, dv2 = 0, rmin = INFINITY, rmax = -INFINITY, vmin = INFINITY, vmax = -INFINITY;
  for (std::size_t j = 1; j + 1 < n; ++j) {
    if (!valid[j]) continue;
    const double dv = (v[j + 1] - v[j - 1]) / 2;
    area += r[j] * dv;
    dv2 += dv * dv;
    rmin = std::min(rmin, rq[j]);
    rmax = std::max(rmax, rq[j]);
    vmin = std::min(vmin, v[j]);
    vmax = std::max(vmax, v[j]);
  }
  const double box = (rmax - rmin) * (vmax - vmin);
  o.loop_area = box > 0 ? area / box : 0.0;
  o.loop_area_z = dv2 > 0 ? std::abs(area) / (std::max(sigma_q, 1e-300) * std::sqrt(dv2)) : 0.0;
  // Correlations in sigmas of their null distribution (white residual: sd 1/sqrt(n)).
  o.corr_V_z = std::abs(o.corr_V_max) * std::sqrt(std::max(1.0, cnt));
  o.corr_dVdt_z = std::abs(o.corr_dVdt_max) * std::sqrt(std::max(1.0, cnt));
  return o;
}

}  // namespace hasel::discrepancy
