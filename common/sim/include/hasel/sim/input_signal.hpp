// Input voltage as a signal of time.
//
// A signal is piecewise: linear pieces between knots (t_k, V_k), and optionally sine pieces
// that replace the linear interpolation between two knots by offset + A sin(2 pi f (t - t0) +
// phase). Two knots at the same time mark a jump (the value at that time is the right-hand
// one). The simulator stops exactly at every knot so that kinks and jumps never fall inside an
// integration step.
//
// Why sine pieces: the terminal current follows C dV/dt, so a sine sampled into linear pieces
// has a current that jumps at every knot and relaxes with r C (microseconds); each jump costs
// the stiff integrator a burst of tiny steps. An analytic sine has no such kinks.
#pragma once

#include <string>
#include <vector>

namespace hasel::sim {

class PiecewiseLinear {
 public:
  PiecewiseLinear() = default;
  /// Knots sorted by time (equal times allowed: a jump). Throws std::invalid_argument on
  /// unsorted or non-finite knots.
  PiecewiseLinear(std::vector<double> t_s, std::vector<double> v_V);

  /// V(t); constant extrapolation before the first and after the last knot. 0 if empty.
  double operator()(double t) const;
  /// The first knot time strictly after t, or +inf.
  double next_knot_after(double t) const;
  /// True when two knots share time t (a discontinuity).
  bool jumps_at(double t) const;
  double start_time() const { return t_.empty() ? 0.0 : t_.front(); }
  double end_time() const { return t_.empty() ? 0.0 : t_.back(); }
  const std::vector<double>& times() const { return t_; }
  const std::vector<double>& values() const { return v_; }

  /// Appends a knot at t >= end_time().
  void append(double t, double v);
  /// Appends a sine piece over [end_time(), end_time() + duration] (knots at both ends).
  void append_sine(double offset_V, double amplitude_V, double frequency_Hz, double duration_s,
                   double phase_rad = 0.0);
  /// Appends another signal shifted so that it starts at this signal's end.
  void append_shifted(const PiecewiseLinear& other);

 private:
  struct SinePiece {
    double t0, t1, offset, amplitude, frequency, phase;
  };
  std::vector<double> t_;
  std::vector<double> v_;
  std::vector<SinePiece> sines_;  ///< sorted, non-overlapping
};

/// Built-in inputs (all return piecewise-linear signals).
PiecewiseLinear constant_input(double v_V, double duration_s);
/// 0 V until t_on, then a jump to v_V held until duration.
PiecewiseLinear step_input(double v_V, double t_on_s, double duration_s);
/// Linear ramp from v0 to v1 over [t0, t0 + ramp], held after.
PiecewiseLinear ramp_input(double v0_V, double v1_V, double t0_s, double ramp_s, double duration_s);
/// offset + amplitude sin(2 pi f t) over [0, duration] (one analytic sine piece).
PiecewiseLinear sine_input(double offset_V, double amplitude_V, double frequency_Hz,
                           double duration_s);

}  // namespace hasel::sim
