// Stage "locate", part 1: where each sample sits. Regimes from the voltage (rising, falling,
// holding, zero after actuation, rest, after a load change), frequency bands of the voltage,
// and the load events of a record.
#include <algorithm>
#include <cmath>

#include "hasel/discrepancy/diagnose.hpp"

namespace hasel::discrepancy {

std::vector<int> segment_regimes(const std::vector<double>& t, const std::vector<double>& v,
                                 const std::vector<LoadEvent>& loads, double load_window_s) {
  const std::size_t n = v.size();
  std::vector<int> reg(n, 0);
  if (n < 3) return reg;
  const double dt = (t.back() - t.front()) / static_cast<double>(n - 1);
  const int hw = std::max(1, static_cast<int>(std::lround(0.01 / dt)));  // 20 ms smoothing
  std::vector<double> vs(n);
  for (std::size_t j = 0; j < n; ++j) {
    double s = 0;
    int c = 0;
    for (int k = -hw; k <= hw; ++k) {
      const long jj = static_cast<long>(j) + k;
      if (jj >= 0 && jj < static_cast<long>(n)) {
        s += v[static_cast<std::size_t>(jj)];
        ++c;
      }
    }
    vs[j] = s / c;
  }
  double vmax = 0;
  for (double x : v) vmax = std::max(vmax, std::abs(x));
  std::vector<double> vd(n, 0.0), noise;
  for (std::size_t j = 1; j + 1 < n; ++j) vd[j] = (vs[j + 1] - vs[j - 1]) / (2 * dt);
  const double thr = std::max(0.05 * vmax, 1e-9);  // 5 % of full scale per second
  bool actuated = false;
  for (std::size_t j = 0; j < n; ++j) {
    if (std::abs(v[j]) > 0.2 * vmax) actuated = true;
    if (vd[j] > thr)
      reg[j] = 1;
    else if (vd[j] < -thr)
      reg[j] = 2;
    else if (std::abs(vs[j]) < 0.05 * vmax)
      reg[j] = actuated ? 4 : 0;
    else
      reg[j] = 3;
  }
  for (const auto& l : loads)
    for (std::size_t j = 0; j < n; ++j)
      if (t[j] >= l.t_s && t[j] < l.t_s + load_window_s) reg[j] = 5;
  return reg;
}

std::vector<int> frequency_bands(const std::vector<double>& t, const std::vector<double>& v,
                                 double split_Hz, double window_s) {
  const std::size_t n = v.size();
  std::vector<int> band(n, 0);
  if (n < 5) return band;
  const double dt = (t.back() - t.front()) / static_cast<double>(n - 1);
  double vmax = 0;
  for (double x : v) vmax = std::max(vmax, std::abs(x));
  if (!(vmax > 0)) return band;
  // Prefix sums of V, V^2 and (dV/dt)^2 (central differences) for O(1) windows.
  std::vector<double> s1(n + 1, 0.0), s2(n + 1, 0.0), sd(n + 1, 0.0);
  for (std::size_t j = 0; j < n; ++j) {
    const std::size_t a = j == 0 ? 0 : j - 1, b = j + 1 < n ? j + 1 : n - 1;
    const double vd = (v[b] - v[a]) / ((b - a) * dt);
    s1[j + 1] = s1[j] + v[j];
    s2[j + 1] = s2[j] + v[j] * v[j];
    sd[j + 1] = sd[j] + vd * vd;
  }
  const auto hw = static_cast<std::size_t>(std::max(2L, std::lround(0.5 * window_s / dt)));
  for (std::size_t j = 0; j < n; ++j) {
    const std::size_t a = j > hw ? j - hw : 0, b = std::min(n, j + hw + 1);
    const double c = static_cast<double>(b - a);
    const double mean = (s1[b] - s1[a]) / c;
    const double var = std::max(0.0, (s2[b] - s2[a]) / c - mean * mean);
    if (std::sqrt(var) < 0.02 * vmax) continue;
    const double f = std::sqrt((sd[b] - sd[a]) / c / var) / (2 * M_PI);
    band[j] = f < split_Hz ? 1 : 2;
  }
  return band;
}

std::vector<LoadEvent> load_events(const io::Experiment& e) {
  std::vector<LoadEvent> out;
  if (e.has("load_mass_kg") && e.has("t_s")) {
    const auto& m = e.column("load_mass_kg");
    const auto& t = e.column("t_s");
    for (std::size_t j = 1; j < m.size(); ++j)
      if (std::isfinite(m[j]) && std::isfinite(m[j - 1]) &&
          std::abs(m[j] - m[j - 1]) > 1e-9 * std::max(1.0, std::abs(m[j - 1])))
        out.push_back({t[j], m[j]});
    return out;
  }
  if (e.meta.contains("load_changes") && e.meta["load_changes"].is_array())
    for (const auto& l : e.meta["load_changes"])
      out.push_back({l.at("t_s").get<double>(), l.at("load_mass_kg").get<double>()});
  return out;
}

}  // namespace hasel::discrepancy
