#include "hasel/sim/input_signal.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

namespace hasel::sim {

PiecewiseLinear::PiecewiseLinear(std::vector<double> t_s, std::vector<double> v_V)
    : t_(std::move(t_s)), v_(std::move(v_V)) {
  if (t_.size() != v_.size())
    throw std::invalid_argument("piecewise-linear input: times and values differ in length");
  for (std::size_t k = 0; k < t_.size(); ++k) {
    if (!std::isfinite(t_[k]) || !std::isfinite(v_[k]))
      throw std::invalid_argument("piecewise-linear input: knot " + std::to_string(k) +
                                  " is not finite");
    if (k > 0 && t_[k] < t_[k - 1])
      throw std::invalid_argument("piecewise-linear input: time decreases at knot " +
                                  std::to_string(k));
  }
}

double PiecewiseLinear::operator()(double t) const {
  if (t_.empty()) return 0.0;
  if (t < t_.front()) return v_.front();
  if (t >= t_.back()) return v_.back();
  // Last knot with t_k <= t: with duplicates this picks the right-hand value of a jump.
  const auto it = std::upper_bound(t_.begin(), t_.end(), t);
  const std::size_t k1 = static_cast<std::size_t>(it - t_.begin());
  const std::size_t k0 = k1 - 1;
  const double dt = t_[k1] - t_[k0];
  if (dt <= 0) return v_[k1];
  return v_[k0] + (v_[k1] - v_[k0]) * (t - t_[k0]) / dt;
}

double PiecewiseLinear::next_knot_after(double t) const {
  const auto it = std::upper_bound(t_.begin(), t_.end(), t);
  return it == t_.end() ? std::numeric_limits<double>::infinity() : *it;
}

bool PiecewiseLinear::jumps_at(double t) const {
  const auto range = std::equal_range(t_.begin(), t_.end(), t);
  if (range.second - range.first < 2) return false;
  const auto k = static_cast<std::size_t>(range.first - t_.begin());
  return v_[k] != v_[k + static_cast<std::size_t>(range.second - range.first) - 1];
}

void PiecewiseLinear::append(double t, double v) {
  if (!std::isfinite(t) || !std::isfinite(v))
    throw std::invalid_argument("piecewise-linear input: appended knot is not finite");
  if (!t_.empty() && t < t_.back())
    throw std::invalid_argument("piecewise-linear input: appended knot goes back in time");
  t_.push_back(t);
  v_.push_back(v);
}

void PiecewiseLinear::append_shifted(const PiecewiseLinear& other) {
  const double shift = end_time() - other.start_time();
  for (std::size_t k = 0; k < other.t_.size(); ++k) append(other.t_[k] + shift, other.v_[k]);
}

PiecewiseLinear constant_input(double v_V, double duration_s) {
  return PiecewiseLinear({0.0, duration_s}, {v_V, v_V});
}

PiecewiseLinear step_input(double v_V, double t_on_s, double duration_s) {
  if (t_on_s <= 0) return PiecewiseLinear({0.0, duration_s}, {v_V, v_V});
  return PiecewiseLinear({0.0, t_on_s, t_on_s, duration_s}, {0.0, 0.0, v_V, v_V});
}

PiecewiseLinear ramp_input(double v0_V, double v1_V, double t0_s, double ramp_s,
                           double duration_s) {
  return PiecewiseLinear({0.0, t0_s, t0_s + ramp_s, std::max(duration_s, t0_s + ramp_s)},
                         {v0_V, v0_V, v1_V, v1_V});
}

PiecewiseLinear sine_input(double offset_V, double amplitude_V, double frequency_Hz,
                           double duration_s, int points_per_period) {
  if (!(frequency_Hz > 0)) throw std::invalid_argument("sine input: frequency must be positive");
  const double dt = 1.0 / (frequency_Hz * std::max(points_per_period, 8));
  const auto n = static_cast<std::size_t>(std::ceil(duration_s / dt));
  std::vector<double> t(n + 1), v(n + 1);
  for (std::size_t k = 0; k <= n; ++k) {
    t[k] = std::min(duration_s, static_cast<double>(k) * dt);
    v[k] = offset_V + amplitude_V * std::sin(2.0 * M_PI * frequency_Hz * t[k]);
  }
  return PiecewiseLinear(std::move(t), std::move(v));
}

}  // namespace hasel::sim
