#include "hasel/identify/experiment_data.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>
#include <sstream>

namespace hasel::identify {
namespace {

[[noreturn]] void fail(const std::string& src, const std::string& what) {
  throw DataError(src + ": " + what);
}

std::string num(double x) {
  std::ostringstream s;
  s.precision(4);
  s << x;
  return s.str();
}

}  // namespace

double median(std::vector<double> x) {
  if (x.empty()) return 0.0;
  const auto mid = x.begin() + static_cast<std::ptrdiff_t>(x.size() / 2);
  std::nth_element(x.begin(), mid, x.end());
  return *mid;
}

bool same_interval(double d, double dt) { return std::abs(d - dt) <= 0.01 * dt + 1e-12; }

std::vector<double> savgol_coefficients(int half, int order, int deriv) {
  const int n = 2 * half + 1;
  Eigen::MatrixXd A(n, order + 1);
  for (int j = 0; j < n; ++j)
    for (int p = 0; p <= order; ++p) A(j, p) = std::pow(static_cast<double>(j - half), p);
  // Row `deriv` of the pseudo-inverse gives the polynomial coefficient; d! turns it into the
  // derivative at the centre.
  const Eigen::MatrixXd pinv = (A.transpose() * A).ldlt().solve(A.transpose());
  double fact = 1.0;
  for (int k = 2; k <= deriv; ++k) fact *= k;
  std::vector<double> c(static_cast<std::size_t>(n));
  for (int j = 0; j < n; ++j) c[static_cast<std::size_t>(j)] = fact * pinv(deriv, j);
  return c;
}

double noise_sigma(const std::vector<double>& x, const std::vector<std::uint8_t>* valid) {
  std::vector<double> d2;
  d2.reserve(x.size());
  for (std::size_t k = 1; k + 1 < x.size(); ++k) {
    if (valid && !((*valid)[k - 1] && (*valid)[k] && (*valid)[k + 1])) continue;
    d2.push_back(std::abs(x[k + 1] - 2.0 * x[k] + x[k - 1]));
  }
  return 1.4826 * median(d2) / std::sqrt(6.0);
}

double fit_percent(const std::vector<double>& y, const std::vector<double>& yhat,
                   const std::vector<std::uint8_t>* mask) {
  double mean = 0.0;
  std::size_t n = 0;
  for (std::size_t k = 0; k < y.size(); ++k)
    if (!mask || (*mask)[k]) {
      mean += y[k];
      ++n;
    }
  if (n == 0) return std::nan("");
  mean /= static_cast<double>(n);
  double num2 = 0.0, den2 = 0.0;
  for (std::size_t k = 0; k < y.size(); ++k) {
    if (mask && !(*mask)[k]) continue;
    num2 += (y[k] - yhat[k]) * (y[k] - yhat[k]);
    den2 += (y[k] - mean) * (y[k] - mean);
  }
  return 100.0 * (1.0 - std::sqrt(num2) / std::sqrt(den2));
}

PreparedExperiment prepare_experiment(const io::Experiment& e, const PrepareOptions& opt) {
  const std::string& src = e.source.empty() ? std::string("(experiment)") : e.source;
  for (const char* c : {"t_s", "v_V", "q_m", "i_A"})
    if (!e.has(c)) fail(src, std::string("missing column '") + c + "'");
  const auto& t0 = e.column("t_s");
  const auto& v0 = e.column("v_V");
  const auto& q0 = e.column("q_m");
  const auto& i0 = e.column("i_A");
  const std::vector<double>* raw = e.has("laser_raw_V") ? &e.column("laser_raw_V") : nullptr;

  // Window of the record.
  std::size_t b = 0, en = t0.size();
  if (opt.t_end_s > opt.t_begin_s) {
    while (b < en && t0[b] < opt.t_begin_s) ++b;
    std::size_t k = b;
    while (k < en && t0[k] < opt.t_end_s) ++k;
    en = k;
  }
  const std::size_t n0 = en - b;
  if (n0 < opt.min_samples)
    fail(src, "too few samples: " + std::to_string(n0) + " (need at least " +
                  std::to_string(opt.min_samples) + ")");
  for (const auto* col : {&t0, &v0, &q0, &i0}) {
    const char* name = col == &t0 ? "t_s" : col == &v0 ? "v_V" : col == &q0 ? "q_m" : "i_A";
    for (std::size_t k = b; k < en; ++k)
      if (!std::isfinite((*col)[k]))
        fail(src, std::string("column '") + name + "' has a non-finite value at data row " +
                      std::to_string(k + 1) + " (line " + std::to_string(k + 2) + ")");
  }
  // Uniform sampling.
  std::vector<double> dts;
  dts.reserve(n0);
  for (std::size_t k = b + 1; k < en; ++k) dts.push_back(t0[k] - t0[k - 1]);
  const double dt0 = median(dts);
  if (!(dt0 > 0)) fail(src, "time column t_s does not increase");
  for (std::size_t k = b + 1; k < en; ++k) {
    const double d = t0[k] - t0[k - 1];
    if (!same_interval(d, dt0))
      fail(src, "unequal sampling: interval before data row " + std::to_string(k + 1) + " is " +
                    num(d) + " s, the median interval is " + num(dt0) +
                    " s (identification needs a uniform sample rate)");
  }
  double mass = opt.load_mass_kg;
  if (!(mass > 0)) {
    if (e.meta.contains("load_mass_kg") && e.meta["load_mass_kg"].is_number())
      mass = e.meta["load_mass_kg"].get<double>();
    if (!(mass > 0) || !std::isfinite(mass))
      fail(src, "no load mass: put \"load_mass_kg\" in " + io::meta_path_for(src) +
                    " or give it explicitly (--mass)");
  }

  // Voltage monitor offset at zero command.
  double v_offset = 0.0;
  const bool has_cmd = e.has("v_cmd_V");
  if (has_cmd && opt.subtract_voltage_offset) {
    const auto& vc = e.column("v_cmd_V");
    std::vector<double> at_zero;
    for (std::size_t k = b; k < en; ++k)
      if (std::isfinite(vc[k]) && vc[k] == 0.0) at_zero.push_back(v0[k]);
    if (at_zero.size() >= 10) v_offset = median(at_zero);
  }
  double i_peak = 0.0;
  for (std::size_t k = b; k < en; ++k) i_peak = std::max(i_peak, std::abs(i0[k]));

  // Dropouts and outliers at the native rate.
  std::vector<std::uint8_t> bad(n0, 0);
  for (std::size_t k = 0; k < n0; ++k) {
    const double qk = q0[b + k];
    if (qk < opt.min_plausible_q_m) bad[k] = 1;
    if (raw) {
      const double r = (*raw)[b + k];
      if (!std::isfinite(r) || r <= opt.rail_low_V || r >= opt.rail_high_V) bad[k] = 1;
    }
  }
  {
    std::vector<double> qn(q0.begin() + static_cast<std::ptrdiff_t>(b),
                           q0.begin() + static_cast<std::ptrdiff_t>(en));
    const double sq = noise_sigma(qn);
    const int w = 3;
    std::vector<double> win;
    for (std::size_t k = 0; k < n0; ++k) {
      if (bad[k]) continue;
      win.clear();
      for (int j = -w; j <= w; ++j) {
        const auto kk = static_cast<std::ptrdiff_t>(k) + j;
        if (kk >= 0 && kk < static_cast<std::ptrdiff_t>(n0) && !bad[static_cast<std::size_t>(kk)])
          win.push_back(qn[static_cast<std::size_t>(kk)]);
      }
      const double dev = std::abs(qn[k] - median(win));
      if (dev > opt.outlier_abs_m && dev > 10.0 * sq) bad[k] = 2;
    }
  }
  std::vector<std::uint8_t> masked(n0, 0);
  for (std::size_t k = 0; k < n0; ++k) {
    if (!bad[k]) continue;
    const std::size_t lo = k >= static_cast<std::size_t>(opt.mask_dilate) ? k - opt.mask_dilate : 0;
    const std::size_t hi = std::min(n0 - 1, k + static_cast<std::size_t>(opt.mask_dilate));
    for (std::size_t j = lo; j <= hi; ++j) masked[j] = 1;
  }
  PreparedExperiment o;
  o.source = src;
  o.mass_kg = mass;
  o.native_samples = n0;
  o.native_masked = static_cast<std::size_t>(std::count(masked.begin(), masked.end(), 1));
  o.voltage_offset_V = v_offset;
  o.has_voltage_command = has_cmd;
  o.current_peak_A = i_peak;
  if (o.native_masked > n0 / 2)
    fail(src, std::to_string(o.native_masked) + " of " + std::to_string(n0) +
                  " laser samples are dropouts or outliers: too little usable data");

  // Decimate by block averaging (q over valid samples only).
  int f = 1;
  if (opt.target_rate_Hz > 0)
    f = std::max(1, static_cast<int>(std::floor(1.0 / (dt0 * opt.target_rate_Hz) + 1e-6)));
  o.decimation = f;
  o.dt_s = dt0 * f;
  const std::size_t nb = n0 / static_cast<std::size_t>(f);
  if (nb < opt.min_samples)
    fail(src,
         "too few samples after decimation to " + num(1.0 / o.dt_s) + " Hz: " + std::to_string(nb));
  o.t.resize(nb);
  o.v.resize(nb);
  o.q.resize(nb);
  o.i.resize(nb);
  o.q_valid.assign(nb, 0);
  for (std::size_t j = 0; j < nb; ++j) {
    double st = 0, sv = 0, si = 0, sq = 0;
    int nq = 0;
    for (int u = 0; u < f; ++u) {
      const std::size_t k = j * static_cast<std::size_t>(f) + static_cast<std::size_t>(u);
      st += t0[b + k];
      sv += v0[b + k];
      si += i0[b + k];
      if (!masked[k]) {
        sq += q0[b + k];
        ++nq;
      }
    }
    o.t[j] = st / f;
    o.v[j] = sv / f - v_offset;
    o.i[j] = si / f;
    o.q_valid[j] = 2 * nq >= f;
    o.q[j] = nq > 0 ? sq / nq : 0.0;
  }
  // Fill invalid q by linear interpolation (only so that filters see a continuous signal;
  // invalid samples are never fitted).
  {
    std::ptrdiff_t last = -1;
    for (std::size_t j = 0; j < nb; ++j) {
      if (!o.q_valid[j]) continue;
      if (last + 1 < static_cast<std::ptrdiff_t>(j)) {
        for (std::size_t u = static_cast<std::size_t>(last + 1); u < j; ++u)
          o.q[u] = last < 0 ? o.q[j]
                            : o.q[last] + (o.q[j] - o.q[last]) * static_cast<double>(u - last) /
                                              static_cast<double>(j - last);
      }
      last = static_cast<std::ptrdiff_t>(j);
    }
    for (std::size_t u = static_cast<std::size_t>(last + 1); u < nb && last >= 0; ++u)
      o.q[u] = o.q[last];
  }
  o.sigma_q_m = noise_sigma(o.q, &o.q_valid);

  // Excitation.
  const auto [vmin, vmax] = std::minmax_element(o.v.begin(), o.v.end());
  if (*vmax - *vmin < opt.min_voltage_range_V)
    fail(src, "no excitation: the voltage v_V varies by only " + num(*vmax - *vmin) +
                  " V over the record");
  double qlo = 1e300, qhi = -1e300;
  for (std::size_t j = 0; j < nb; ++j)
    if (o.q_valid[j]) {
      qlo = std::min(qlo, o.q[j]);
      qhi = std::max(qhi, o.q[j]);
    }
  if (!(qhi - qlo > std::max(20.0 * o.sigma_q_m, 1e-7)))
    fail(src, "no response: q_m varies by only " + num(qhi - qlo) + " m (noise " +
                  num(o.sigma_q_m) + " m)");

  // Baseline of q at settled rest samples: least-squares line in t - t[0].
  {
    const double vabs = std::max(std::abs(*vmax), std::abs(*vmin));
    const double thr = opt.baseline_v_fraction * vabs;
    double last_high = -1e300;
    double s0 = 0, s1 = 0, s2 = 0, sy = 0, sty = 0;
    double t_first = 1e300, t_last = -1e300;
    for (std::size_t j = 0; j < nb; ++j) {
      if (std::abs(o.v[j]) >= thr) {
        last_high = o.t[j];
        continue;
      }
      if (o.t[j] - last_high < opt.baseline_settle_s || !o.q_valid[j]) continue;
      const double tt = o.t[j] - o.t[0];
      t_first = std::min(t_first, tt);
      t_last = std::max(t_last, tt);
      s0 += 1;
      s1 += tt;
      s2 += tt * tt;
      sy += o.q[j];
      sty += tt * o.q[j];
    }
    const double det = s0 * s2 - s1 * s1;
    o.baseline_samples = static_cast<std::size_t>(s0);
    // A rate only when the rest samples span at least half the record (otherwise its noise,
    // extrapolated over the record, would exceed what it corrects): else an offset only.
    const double span = t_last - t_first, dur = o.t[nb - 1] - o.t[0];
    if (s0 >= 10 && det > 1e-12 * s0 * s0 && span >= 0.5 * dur) {
      o.baseline_offset_m = (s2 * sy - s1 * sty) / det;
      o.baseline_rate_m_per_s = (s0 * sty - s1 * sy) / det;
    } else if (s0 >= 1) {
      o.baseline_offset_m = sy / s0;
    }
    o.q_force.resize(nb);
    for (std::size_t j = 0; j < nb; ++j)
      o.q_force[j] = o.q[j] - o.baseline_offset_m - o.baseline_rate_m_per_s * (o.t[j] - o.t[0]);
  }

  // Savitzky-Golay derivatives.
  const int hw =
      std::max(opt.sg_order / 2 + 1, static_cast<int>(std::lround(0.5 * opt.sg_window_s / o.dt_s)));
  if (nb < static_cast<std::size_t>(4 * hw + 4))
    fail(src, "too few samples (" + std::to_string(nb) + ") for the derivative window of " +
                  num(opt.sg_window_s) + " s");
  const auto c1 = savgol_coefficients(hw, opt.sg_order, 1);
  const auto c2 = savgol_coefficients(hw, opt.sg_order, 2);
  o.qdot.assign(nb, 0.0);
  o.qddot.assign(nb, 0.0);
  o.vdot.assign(nb, 0.0);
  o.force_valid.assign(nb, 0);
  const double contact = opt.contact_threshold_m > 0
                             ? opt.contact_threshold_m
                             : std::max(10.0 * o.sigma_q_m, 0.01 * (qhi - qlo));
  // Kinks of v: second differences far above their noise (sqrt(6) sigma_v).
  std::vector<std::uint8_t> kink(nb, 0);
  if (opt.mask_voltage_kinks) {
    const double sv = noise_sigma(o.v);
    const double thr = std::max(10.0 * std::sqrt(6.0) * sv, 1e-3 * (*vmax - *vmin));
    for (std::size_t j = 1; j + 1 < nb; ++j)
      kink[j] = std::abs(o.v[j + 1] - 2 * o.v[j] + o.v[j - 1]) > thr;
  }
  for (std::size_t j = static_cast<std::size_t>(hw); j + static_cast<std::size_t>(hw) < nb; ++j) {
    double d1 = 0, d2 = 0;
    bool ok = true;
    for (int u = -hw; u <= hw; ++u) {
      const std::size_t k = static_cast<std::size_t>(static_cast<std::ptrdiff_t>(j) + u);
      d1 += c1[static_cast<std::size_t>(u + hw)] * o.q_force[k];
      d2 += c2[static_cast<std::size_t>(u + hw)] * o.q_force[k];
      ok = ok && o.q_valid[k] && o.q_force[k] > contact && !kink[k];
    }
    double dv = 0;
    for (int u = -hw; u <= hw; ++u)
      dv += c1[static_cast<std::size_t>(u + hw)] *
            o.v[static_cast<std::size_t>(static_cast<std::ptrdiff_t>(j) + u)];
    o.vdot[j] = dv / o.dt_s;
    o.qdot[j] = d1 / o.dt_s;
    o.qddot[j] = d2 / (o.dt_s * o.dt_s);
    o.force_valid[j] = ok;
  }

  // Current-monitor offset: median over quiet samples (voltage and position steady), where the
  // true current d(C V)/dt is zero.
  {
    std::vector<double> vd(nb, 0.0);
    for (std::size_t j = 1; j + 1 < nb; ++j) vd[j] = (o.v[j + 1] - o.v[j - 1]) / (2 * o.dt_s);
    const double sv = noise_sigma(o.v) * std::sqrt(2.0) / (2 * o.dt_s);
    std::vector<double> quiet;
    for (std::size_t j = static_cast<std::size_t>(hw); j + static_cast<std::size_t>(hw) < nb; ++j) {
      const double vref = std::max(std::abs(o.v[j]), 1.0);
      if (std::abs(vd[j]) < std::max(5.0 * sv, 0.01 * vref) && o.q_valid[j] &&
          std::abs(o.qdot[j]) < 1e-3)
        quiet.push_back(o.i[j]);
    }
    o.current_offset_A = quiet.size() > 10 ? median(quiet) : 0.0;
    for (double& x : o.i) x -= o.current_offset_A;
    o.sigma_i_A = noise_sigma(o.i);
    std::size_t lim = 0;
    for (double x : o.i) lim += std::abs(x) >= 0.9 * i_peak;
    o.current_limited_fraction = static_cast<double>(lim) / static_cast<double>(nb);
  }
  // Charge by trapezoidal integration of the current; the residual offset makes it drift, so a
  // line a + b t fitted to Q at low-voltage samples (where Q = C V is ~0) is removed.
  {
    o.Q_int.assign(nb, 0.0);
    for (std::size_t j = 1; j < nb; ++j)
      o.Q_int[j] = o.Q_int[j - 1] + 0.5 * (o.i[j] + o.i[j - 1]) * o.dt_s;
    double s0 = 0, s1 = 0, s2 = 0, sy = 0, sty = 0;
    for (std::size_t j = 0; j < nb; ++j) {
      if (std::abs(o.v[j]) > 0.02 * std::max(std::abs(*vmax), std::abs(*vmin))) continue;
      s0 += 1;
      s1 += o.t[j];
      s2 += o.t[j] * o.t[j];
      sy += o.Q_int[j];
      sty += o.t[j] * o.Q_int[j];
    }
    const double det = s0 * s2 - s1 * s1;
    if (s0 >= 2 && det > 0) {
      const double a = (s2 * sy - s1 * sty) / det, bb = (s0 * sty - s1 * sy) / det;
      for (std::size_t j = 0; j < nb; ++j) o.Q_int[j] -= a + bb * o.t[j];
    }
  }
  return o;
}

PreparedExperiment load_experiment(const std::string& path, const PrepareOptions& opt) {
  io::Experiment e;
  try {
    e = io::read_experiment(path);
  } catch (const io::CsvError& ex) {
    throw DataError(ex.what());
  }
  return prepare_experiment(e, opt);
}

}  // namespace hasel::identify
