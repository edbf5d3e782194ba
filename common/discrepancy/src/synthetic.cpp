#include <algorithm>
#include <cmath>
#include <random>

#include "hasel/discrepancy/diagnose.hpp"

namespace hasel::discrepancy {
namespace {

/// Trapezoid pulse of `level` on [a, b] with linear ramps of `ramp` seconds.
double trap(double x, double a, double b, double level, double ramp) {
  if (x <= a || x >= b + ramp) return 0.0;
  if (x < a + ramp) return level * (x - a) / ramp;
  if (x <= b) return level;
  return level * (1.0 - (x - b) / ramp);
}

/// Piecewise-linear voltage through (time, level) knots, held after the last one.
double knots(double x, const std::vector<std::pair<double, double>>& k) {
  if (k.empty() || x <= k.front().first) return k.empty() ? 0.0 : k.front().second;
  for (std::size_t j = 1; j < k.size(); ++j)
    if (x < k[j].first)
      return k[j - 1].second +
             (k[j].second - k[j - 1].second) * (x - k[j - 1].first) / (k[j].first - k[j - 1].first);
  return k.back().second;
}

}  // namespace

const std::vector<std::string>& synthetic_profile_names() {
  static const std::vector<std::string> k{"steps",    "sines", "single-step",  "staircase",
                                          "triangle", "chirp", "random-steps", "slow-step"};
  return k;
}

double synthetic_voltage(int profile, double x, double D, double volts, unsigned seed) {
  constexpr double kPi = 3.14159265358979323846;
  switch (profile) {
    case 0:  // two trapezoid levels with long holds
      return trap(x, 0.05 * D, 0.35 * D, volts, 0.05) +
             trap(x, 0.5 * D, 0.75 * D, 0.6 * volts, 0.05);
    case 1: {  // biased sines at 1 and 2 Hz, whole periods (V and dV/dt continuous)
      const double a = 0.05 * D, m = 0.5 * D, b = 0.9 * D;
      const double e1 = a + std::floor((m - a) * 1.0) / 1.0,
                   e2 = m + std::floor((b - m) * 2.0) / 2.0;
      if (x > a && x < e1) return 0.5 * volts * (1 - std::cos(2 * kPi * 1.0 * (x - a)));
      if (x >= m && x < e2) return 0.35 * volts * (1 - std::cos(2 * kPi * 2.0 * (x - m)));
      return 0.0;
    }
    case 2:  // one level, one long hold
      return trap(x, 0.05 * D, 0.6 * D, volts, 0.04);
    case 3: {  // staircase up and down, 80 ms ramps
      const double s = D / 7.0, r = 0.08;
      return knots(x, {{0.3 * s, 0},
                       {0.3 * s + r, 0.3 * volts},
                       {s, 0.3 * volts},
                       {s + r, 0.6 * volts},
                       {2 * s, 0.6 * volts},
                       {2 * s + r, volts},
                       {3 * s, volts},
                       {3 * s + r, 0.45 * volts},
                       {4 * s, 0.45 * volts},
                       {4 * s + r, 0.8 * volts},
                       {5 * s, 0.8 * volts},
                       {5 * s + r, 0},
                       {D, 0}});
    }
    case 4: {  // slow triangle, two periods of D/3, then rest
      const double P = D / 3.0, a = 0.05 * D;
      if (x <= a || x >= a + 2 * P) return 0.0;
      const double u = std::fmod(x - a, P) / P;
      return volts * (u < 0.5 ? 2 * u : 2 - 2 * u);
    }
    case 5: {  // biased chirp 0.5 -> 5 Hz over the middle 80 %
      const double a = 0.05 * D, b = 0.85 * D;
      if (x <= a || x >= b) return 0.0;
      const double T = b - a, f0 = 0.5, f1 = 5.0, u = x - a;
      // Stop at the last whole period: cycles(u) = f0 u + (f1 - f0) u^2 / (2 T).
      const double c = 0.5 * (f1 - f0) / T, whole = std::floor(f0 * T + c * T * T);
      const double u_end = (-f0 + std::sqrt(f0 * f0 + 4 * c * whole)) / (2 * c);
      if (u >= u_end) return 0.0;
      const double phase = 2 * kPi * (f0 * u + c * u * u);
      return 0.45 * volts * (1 - std::cos(phase));
    }
    case 6: {  // random levels every 0.6-1.4 s, ramps 20-80 ms (off the sample grid)
      std::mt19937 rng(seed * 7919u + 13u);
      std::uniform_real_distribution<double> hold(0.6, 1.4), ramp(0.02, 0.08), lev(0.0, 1.0);
      std::vector<std::pair<double, double>> k{{0.0, 0.0}};
      double tt = 0.3, last = 0;
      while (tt < 0.92 * D) {
        const double r = ramp(rng);
        const double L = lev(rng) < 0.25 ? 0.0 : volts * (0.25 + 0.75 * lev(rng));
        k.push_back({tt, last});
        k.push_back({tt + r, L});
        last = L;
        tt += r + hold(rng);
      }
      k.push_back({tt, last});
      k.push_back({tt + 0.05, 0.0});
      return knots(x, k);
    }
    case 7:  // one level reached by slow (1 s) ramps: no dynamics excited
      return trap(x, 0.05 * D, 0.6 * D, volts, 1.0);
    default:
      throw std::invalid_argument("synthetic_voltage: unknown profile " + std::to_string(profile));
  }
}

io::Experiment synthetic_record(const model::ModelParams& truth, const EffectParams& effects,
                                double mass_kg, int profile, double duration_s, double rate_Hz,
                                double volts, double q_noise_m, double i_noise_A, unsigned seed,
                                const std::vector<LoadEvent>& loads) {
  // The truth is integrated on a grid 4x finer than the record (2 substeps each), the delay
  // applied there (Catmull-Rom), then sampled: q as point samples (a laser), i as the mean over
  // each sampling interval (an integrating converter).
  constexpr int kOver = 4;
  const std::size_t n = static_cast<std::size_t>(std::lround(duration_s * rate_Hz)) + 1;
  const std::size_t nf = (n - 1) * kOver + 1;
  std::vector<double> tf(nf), vf(nf);
  for (std::size_t k = 0; k < nf; ++k) {
    tf[k] = static_cast<double>(k) / (rate_Hz * kOver);
    vf[k] = synthetic_voltage(profile, tf[k], duration_s, volts, seed);
  }
  AugOptions ao;
  ao.substeps = 2;
  const auto tr = simulate_record<double>(truth, effects, mass_kg, tf, vf, 1.0 / (rate_Hz * kOver),
                                          0.0, ao, false, loads);
  std::mt19937 rng(seed);
  std::normal_distribution<double> nq(0.0, q_noise_m), ni(0.0, i_noise_A);
  std::vector<double> t(n), v(n), q(n), i(n);
  for (std::size_t k = 0; k < n; ++k) {
    const std::size_t j = k * kOver;
    t[k] = static_cast<double>(k) / rate_Hz;
    v[k] = vf[j];
    double im = 0;
    if (k == 0) {
      im = tr.i[0];
    } else {
      for (int u = 0; u < kOver; ++u) im += tr.i[j - static_cast<std::size_t>(u)];
      im /= kOver;
    }
    q[k] = tr.q[j] + nq(rng);
    i[k] = im + ni(rng);
  }
  io::Experiment e;
  e.columns = {"t_s", "v_V", "q_m", "i_A"};
  e.values = {t, v, q, i};
  if (!loads.empty()) {
    std::vector<double> m(n, mass_kg);
    std::size_t next = 0;
    double cur = mass_kg;
    for (std::size_t k = 0; k < n; ++k) {
      while (next < loads.size() && loads[next].t_s <= t[k]) cur = loads[next++].mass_kg;
      m[k] = cur;
    }
    e.columns.push_back("load_mass_kg");
    e.values.push_back(m);
  }
  e.meta = {{"load_mass_kg", mass_kg}, {"description", "synthetic discrepancy record"}};
  const auto& names = synthetic_profile_names();
  e.source = "synthetic-" +
             (profile >= 0 && profile < static_cast<int>(names.size())
                  ? names[static_cast<std::size_t>(profile)]
                  : std::string("?")) +
             "-" + std::to_string(static_cast<int>(volts)) + "V";
  return e;
}

}  // namespace hasel::discrepancy
