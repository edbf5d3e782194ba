// Benchmark (prints figures; not a test): 10 s of the default rig (5 kV step, then a 1 Hz
// sine) with 1 kHz output, by CVODE and by classic RK4 at the largest step that stays stable.
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <vector>

#include "hasel/model/model_file.hpp"
#include "hasel/sim/simulator.hpp"

using namespace hasel;
using Clock = std::chrono::steady_clock;

namespace {

sim::PiecewiseLinear bench_input() {
  auto v = sim::step_input(5000, 0.0, 2.0);
  v.append_shifted(sim::sine_input(4000, 2000, 1.0, 8.0));
  return v;
}

struct Rk4Result {
  bool stable;
  double q_end;
  std::size_t outputs;
};

// RK4 with the same rest-stop rule as the simulator; output sampled every 1 ms.
Rk4Result rk4_run(const model::HaselModel& m, const sim::PiecewiseLinear& v, double T, double h) {
  model::State x{};
  const double qmax = m.full_zip_stroke();
  std::size_t outputs = 0;
  double next_out = 0;
  auto f = [&](const model::State& s, double t) { return m.dynamics(s, v(t)); };
  auto add = [](const model::State& a, const model::State& d, double k) {
    return model::State{a.q + k * d.q, a.p + k * d.p, a.Q + k * d.Q};
  };
  const auto n = static_cast<long>(std::ceil(T / h));
  for (long k = 0; k < n; ++k) {
    const double t = k * h;
    if (t >= next_out) ++outputs, next_out += 1e-3;
    const auto k1 = f(x, t), k2 = f(add(x, k1, h / 2), t + h / 2),
               k3 = f(add(x, k2, h / 2), t + h / 2), k4 = f(add(x, k3, h), t + h);
    x.q += h / 6 * (k1.q + 2 * k2.q + 2 * k3.q + k4.q);
    x.p += h / 6 * (k1.p + 2 * k2.p + 2 * k3.p + k4.p);
    x.Q += h / 6 * (k1.Q + 2 * k2.Q + 2 * k3.Q + k4.Q);
    if (x.q < 0) x.q = 0, x.p = std::max(0.0, x.p);
    if (!std::isfinite(x.q) || !std::isfinite(x.Q) || x.q > 2 * qmax || std::abs(x.Q) > 1e-3)
      return {false, x.q, outputs};
  }
  return {true, x.q, outputs};
}

}  // namespace

int main() {
  const auto params = model::default_rig_params();
  const auto input = bench_input();
  const double T = input.end_time();
  const model::HaselModel m(params, 0.2);
  std::printf("bench_sim\n");

  // CVODE at three tolerances; accuracy is the largest |q - q_ref| against rtol 1e-10.
  sim::SimOptions ref_opt;
  ref_opt.rtol = 1e-10;
  const auto ref = sim::simulate(params, 0.2, input, T, 1000, {}, ref_opt);
  sim::SimOptions opt;
  opt.rtol = 1e-6;
  double wall_cvode = 0, q_cvode = 0;
  for (double rtol : {1e-6, 1e-5, 1e-4}) {
    sim::SimOptions o;
    o.rtol = rtol;
    // Median of 9 runs: a single run's wall time swings by +-20 % when other work shares the
    // two cores; the median is what a user sees, the best run what the code can do.
    const int reps = 9;
    std::vector<sim::SimPoint> pts;
    std::vector<double> walls;
    for (int r = 0; r < reps; ++r) {
      const auto t0 = Clock::now();
      pts = sim::simulate(params, 0.2, input, T, 1000, {}, o);
      walls.push_back(std::chrono::duration<double>(Clock::now() - t0).count());
    }
    std::sort(walls.begin(), walls.end());
    const double wall = walls[reps / 2];
    double err = 0;
    for (std::size_t k = 0; k < pts.size(); ++k)
      err = std::max(err, std::abs(pts[k].q_m - ref[k].q_m));
    std::printf(
        "  CVODE BDF rtol %.0e: wall %.4f s (median of %d) -> %6.0f x real time (best run %.0f x), "
        "max |q - q_ref| %.3f um\n",
        rtol, wall, reps, T / wall, T / walls.front(), err * 1e6);
    if (rtol == opt.rtol) wall_cvode = wall, q_cvode = pts.back().q_m;
  }
  auto t0 = Clock::now();

  // Largest stable RK4 step: bisection on 1 s of the same input (stability is set by the
  // electrical pole -1/(rC), which the first second already visits at its largest C).
  // "Stable" also requires the answer to stay within 1 % of CVODE's at t = 1 s: a step just
  // past the stability limit can stay bounded yet be wrong.
  const double q_ref_1s = sim::simulate(params, 0.2, input, 1.0, 1000, {}, opt).back().q_m;
  auto ok = [&](const Rk4Result& r, double q_ref) {
    return r.stable && std::abs(r.q_end - q_ref) <= 0.01 * std::abs(q_ref);
  };
  double lo = 1e-8, hi = 1e-4;
  for (int it = 0; it < 30; ++it) {
    const double mid = std::sqrt(lo * hi);
    (ok(rk4_run(m, input, 1.0, mid), q_ref_1s) ? lo : hi) = mid;
  }
  double h = lo;
  auto rk = rk4_run(m, input, T, h);
  while (!ok(rk, q_cvode)) h *= 0.95, rk = rk4_run(m, input, T, h);  // over the whole run
  t0 = Clock::now();
  rk = rk4_run(m, input, T, h);
  const double wall_rk4 = std::chrono::duration<double>(Clock::now() - t0).count();

  std::printf("  (above: %.0f s of the default rig, 5 kV step then 1 Hz sine, 1 kHz output)\n", T);
  std::printf("  reference for RK4: CVODE rtol %.0e, q_end %.4f mm\n", opt.rtol, q_cvode * 1e3);
  std::printf(
      "  RK4 fixed step %.3g s (largest stable): wall %.4f s -> %.1f x real time  (q_end %.4f "
      "mm)\n",
      h, wall_rk4, T / wall_rk4, rk.q_end * 1e3);
  std::printf("  ratio CVODE / RK4 speed: %.1f\n", wall_rk4 / wall_cvode);
  std::printf("  target CVODE >= 1000 x real time at rtol %.0e: %s\n", opt.rtol,
              T / wall_cvode >= 1000 ? "met" : "NOT met");
  return 0;
}
