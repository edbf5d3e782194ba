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
  if (!sines_.empty()) {
    // Last sine piece starting at or before t.
    auto it = std::upper_bound(sines_.begin(), sines_.end(), t,
                               [](double x, const SinePiece& s) { return x < s.t0; });
    if (it != sines_.begin()) {
      const SinePiece& s = *(it - 1);
      if (t >= s.t0 && t < s.t1)
        return s.offset + s.amplitude * std::sin(2.0 * M_PI * s.frequency * (t - s.t0) + s.phase);
    }
  }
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
  for (SinePiece s : other.sines_) {
    s.t0 += shift;
    s.t1 += shift;
    sines_.push_back(s);
  }
}

void PiecewiseLinear::append_sine(double offset_V, double amplitude_V, double frequency_Hz,
                                  double duration_s, double phase_rad) {
  if (!(frequency_Hz > 0) || !std::isfinite(frequency_Hz))
    throw std::invalid_argument("sine input: frequency must be positive");
  if (!(duration_s > 0)) throw std::invalid_argument("sine input: duration must be positive");
  const double t0 = end_time();
  const double t1 = t0 + duration_s;
  append(t0, offset_V + amplitude_V * std::sin(phase_rad));
  append(t1, offset_V + amplitude_V * std::sin(2.0 * M_PI * frequency_Hz * duration_s + phase_rad));
  sines_.push_back({t0, t1, offset_V, amplitude_V, frequency_Hz, phase_rad});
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
                           double duration_s) {
  PiecewiseLinear s;
  s.append_sine(offset_V, amplitude_V, frequency_Hz, duration_s);
  return s;
}

}  // namespace hasel::sim
