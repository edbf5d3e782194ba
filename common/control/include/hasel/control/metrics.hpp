// Closed-loop metrics: the paper's relative error e_r = |q - q*| / q* on the plateaus (Figs. 8,
// 11), max and RMS error (Fig. 9), amplitude ratio and phase per sine (Fig. 10), settling time,
// overshoot, the voltage range, and the recovery after load changes (Fig. 11).
#pragma once

#include <string>
#include <vector>

#include "hasel/control/reference.hpp"

namespace hasel::control {

struct MetricsConfig {
  double plateau_settle_s = 0.5;  ///< e_r on a plateau is taken after this much of it
  double band = 0.02;             ///< settling / recovery band, fraction of q*
  double band_floor_m = 5e-6;     ///< ... but never tighter than this (noise floor)
  double sine_skip_periods = 1;   ///< transient periods dropped before fitting a sine
  double track_start_s = -1;      ///< max/RMS errors from here (-1: end of the first segment)
  double ss_window_s = 0.3;       ///< steady-state error: mean over the last part of a window
};

struct PlateauMetrics {
  int segment = -1;
  std::string label;
  double t0_s = 0, t1_s = 0, q_ref_m = 0;
  double max_er = 0, mean_er = 0;
  double settling_s = -1;  ///< -1: never within the band
  double overshoot = 0;    ///< beyond the new level, fraction of the change
};

struct SineMetrics {
  int segment = -1;
  std::string label;
  double frequency_Hz = 0;
  double amplitude_ratio = 0;
  double phase_lag_deg = 0;  ///< positive: q lags q*
  double max_error_m = 0;
};

struct LoadEventMetrics {
  double t_s = 0, mass_kg = 0, q_ref_m = 0;
  double peak_deviation_m = 0;
  double recovery_s = -1;  ///< time until |e| stays within band x q*; -1: never
  double ss_error_m = 0;   ///< mean error over the end of the window
};

struct Metrics {
  double max_abs_error_m = 0, rms_error_m = 0;
  double max_er_plateau = 0;
  double v_min_V = 0, v_max_V = 0;
  double saturated_fraction = 0;
  std::vector<PlateauMetrics> plateaus;
  std::vector<SineMetrics> sines;
  std::vector<LoadEventMetrics> loads;
  bool finite = true;
};

struct TraceView {
  const std::vector<double>& t;
  const std::vector<double>& q;  ///< true stroke
  const std::vector<double>& q_ref;
  const std::vector<double>& v;  ///< applied voltage
  const std::vector<double>& v_unsat;
};

Metrics compute_metrics(const TraceView& tr, const Trajectory& ref,
                        const std::vector<std::pair<double, double>>& load_changes,
                        const MetricsConfig& cfg);

/// Least-squares fit of x(t) = c + a cos(w t) + b sin(w t): amplitude and phase [rad].
void fit_sine(const std::vector<double>& t, const std::vector<double>& x, double f_Hz,
              std::size_t i0, std::size_t i1, double* amplitude, double* phase);

}  // namespace hasel::control
