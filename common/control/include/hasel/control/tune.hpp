// Gain search on the model (hasel tune): minimise a tracking cost over a set of scenarios under
// the voltage limit, with a stability-margin check; optionally the worst case over a robustness
// set of plants (mass, stiffness, extra sensor delay, laser noise), and the classical loop
// margins (gain, phase, delay) of the linearised sampled loop.
#pragma once

#include <cmath>
#include <functional>
#include <string>
#include <vector>

#include "hasel/control/config_files.hpp"

namespace hasel::control {

struct TuneCase {
  std::string name;
  ClosedLoopConfig config;  ///< controller part is replaced by the candidate
  double weight = 1.0;
};

/// One plant of a robustness set: the scenario's plant with its load mass and spring stiffness
/// scaled, an extra delay on the measured stroke (the sensor_delay effect, q_meas(t) =
/// q(t - tau_d)) and a laser noise.
struct PlantVariant {
  std::string name = "nominal";
  double mass_scale = 1, stiffness_scale = 1;
  double sensor_delay_s = 0;
  double q_noise_m = -1;  ///< < 0: the scenario's own
};

/// The box: the nominal plant at delays {0, delay/2, delay}, and the four corners mass x
/// {1 - dm, 1 + dm}, stiffness x {1 - dk, 1 + dk} at delays {0, delay}; every variant with
/// the laser noise `noise_m` (< 0: the scenario's). 11 plants.
std::vector<PlantVariant> robustness_set(double dm = 0.2, double dk = 0.2, double delay_s = 2e-3,
                                         double noise_m = 5e-6);
/// The scenario with the variant's plant. Throws std::invalid_argument for a non-positive scale,
/// a negative or non-finite delay, or non-finite noise.
ClosedLoopConfig apply_variant(ClosedLoopConfig c, const PlantVariant& v);

struct CaseScore {
  std::string name;
  std::string variant = "nominal";
  double cost = 0;  ///< normalised tracking cost (see tracking_cost)
  Metrics metrics;
};

struct TuneScore {
  double cost = 0;
  double stability_margin = 0;  ///< 1 - max |eigenvalue| of the linearised loop (> 0: stable)
  bool feasible = true;
  /// Every (scenario, plant variant) run; `cost` sums over the scenarios the weight times the
  /// worst variant's cost.
  std::vector<CaseScore> cases;
};

/// Cost of one run: RMS error over the tracking window relative to the reference span, plus
/// penalties for plateau e_r, sine amplitude/phase errors, non-convergence and saturation.
double tracking_cost(const Metrics& m, double ref_span_m);

/// Worst spectral radius of the sampled closed loop (charge map Q_{k+1} = C V_k + mechanics +
/// state feedback, estimator left out) linearised at strokes in [q_lo, q_hi], plant mass
/// x {0.8, 1, 1.2} and stiffness x {0.9, 1, 1.1}, with every feedback gain multiplied by
/// gain_factor (1.5: a 3.5 dB gain margin). Returns 1 - rho_max: > 0 stable. The integral mode
/// sits near 1 by design (rho ~ 1 - T/T_i), so the number is small; its sign is the check.
double stability_margin(const ControllerConfig& c, const model::ModelParams& params, double q_lo_m,
                        double q_hi_m, double gain_factor = 1.0);

/// Margins of the sampled loop linearised as in stability_margin (plant x = (dq, dv, dQ) from
/// the voltage command dV, controller dV = a x + a_c x_c with its integral), the worst over
/// strokes in [q_lo, q_hi] and the plants mass x {0.8, 1, 1.2}, stiffness x {0.9, 1, 1.1}:
/// - gain margin: the factor on the whole feedback (as an amplifier gain error would be) at
///   which the closed loop's spectral radius reaches 1 (searched up to 40 dB);
/// - delay margin: the extra delay of the measured mechanics (dq, dv; the charge is not
///   delayed) at which it does (up to 20 periods; fractional delays interpolated);
/// - phase margin: 180 deg + arg L at the gain crossovers |L| = 1 of the loop broken at the
///   voltage command, L(z) = -K(z) P(z) on the unit circle (0.05 Hz .. Nyquist).
/// A loop already unstable at some point has gain and delay margins 0 and `stable` false.
struct LoopMargins {
  double gain_margin_dB = INFINITY;
  double phase_margin_deg = INFINITY;  ///< inf: no gain crossover
  double crossover_Hz = 0;             ///< of the worst phase margin
  double delay_margin_s = INFINITY;
  bool stable = true;
};
LoopMargins loop_margins(const ControllerConfig& c, const model::ModelParams& params, double q_lo_m,
                         double q_hi_m);

/// Cost of the controller over the scenarios, each run on every plant of `variants` (empty:
/// the scenario's own plant), `threads` runs at a time.
TuneScore evaluate(const ControllerFile& c, const std::vector<TuneCase>& cases,
                   const std::vector<PlantVariant>& variants = {}, int threads = 1);

struct TuneOptions {
  int max_evaluations = 40;
  double min_margin = 0.0;
  std::vector<PlantVariant> variants;  ///< robustness set (empty: the scenarios' plants)
  int threads = 1;
  std::function<void(int, double, const ControllerFile&)> progress;
};

/// Pattern search in log space over kp (with a1 fixed, only the product matters), a2, kQ and
/// (for IA) Ki. Returns the best file found (the start if nothing beat it).
ControllerFile tune(const ControllerFile& start, const std::vector<TuneCase>& cases,
                    const TuneOptions& opt, TuneScore* before, TuneScore* after);

}  // namespace hasel::control
