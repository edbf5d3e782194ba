// Gain search on the model (hasel tune): minimise a tracking cost over a set of scenarios under
// the voltage limit, with a stability-margin check.
#pragma once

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

struct CaseScore {
  std::string name;
  double cost = 0;  ///< normalised tracking cost (see tracking_cost)
  Metrics metrics;
};

struct TuneScore {
  double cost = 0;
  double stability_margin = 0;  ///< 1 - max |eigenvalue| of the linearised loop (> 0: stable)
  bool feasible = true;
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

TuneScore evaluate(const ControllerFile& c, const std::vector<TuneCase>& cases);

struct TuneOptions {
  int max_evaluations = 40;
  double min_margin = 0.0;
  std::function<void(int, double, const ControllerFile&)> progress;
};

/// Pattern search in log space over kp (with a1 fixed, only the product matters), a2, kQ and
/// (for IA) Ki. Returns the best file found (the start if nothing beat it).
ControllerFile tune(const ControllerFile& start, const std::vector<TuneCase>& cases,
                    const TuneOptions& opt, TuneScore* before, TuneScore* after);

}  // namespace hasel::control
