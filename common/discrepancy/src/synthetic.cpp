#include <cmath>
#include <random>

#include "hasel/discrepancy/diagnose.hpp"

namespace hasel::discrepancy {

io::Experiment synthetic_record(const model::ModelParams& truth, const EffectParams& effects,
                                double mass_kg, int profile, double duration_s, double rate_Hz,
                                double volts, double q_noise_m, double i_noise_A, unsigned seed) {
  const std::size_t n = static_cast<std::size_t>(std::lround(duration_s * rate_Hz)) + 1;
  std::vector<double> t(n), v(n);
  const double D = duration_s, ramp = 0.05;
  auto trap = [&](double x, double a, double b, double level) {  // trapezoid pulse on [a, b]
    if (x <= a || x >= b + ramp) return 0.0;
    if (x < a + ramp) return level * (x - a) / ramp;
    if (x <= b) return level;
    return level * (1.0 - (x - b) / ramp);
  };
  for (std::size_t k = 0; k < n; ++k) {
    const double x = static_cast<double>(k) / rate_Hz;
    t[k] = x;
    if (profile == 0) {
      v[k] = trap(x, 0.05 * D, 0.35 * D, volts) + trap(x, 0.5 * D, 0.75 * D, 0.6 * volts);
    } else {
      const double a = 0.05 * D, m = 0.5 * D, b = 0.9 * D;
      if (x > a && x < m) v[k] = 0.5 * volts * (1 - std::cos(2 * M_PI * 1.0 * (x - a)));
      else if (x >= m && x < b) v[k] = 0.35 * volts * (1 - std::cos(2 * M_PI * 2.0 * (x - m)));
      else v[k] = 0.0;
    }
  }
  AugOptions ao;
  ao.substeps = 8;
  const auto tr = simulate_augmented<double>(truth, effects, mass_kg, t, v, ao);
  std::mt19937 rng(seed);
  std::normal_distribution<double> nq(0.0, q_noise_m), ni(0.0, i_noise_A);
  std::vector<double> q(n), i(n);
  for (std::size_t k = 0; k < n; ++k) {
    q[k] = tr.q[k] + nq(rng);
    i[k] = tr.i[k] + ni(rng);
  }
  io::Experiment e;
  e.columns = {"t_s", "v_V", "q_m", "i_A"};
  e.values = {t, v, q, i};
  e.meta = {{"load_mass_kg", mass_kg}, {"description", "synthetic discrepancy record"}};
  e.source = std::string("synthetic-") + (profile == 0 ? "steps" : "sines") + "-" +
             std::to_string(static_cast<int>(volts)) + "V";
  return e;
}

}  // namespace hasel::discrepancy
