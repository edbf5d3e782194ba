// Identification of the HASEL model's coefficients from experiments (paper Section IV-B).
//
// Two objectives, run in this order by identify():
//  1. Mechanical force fit (the paper's): with the measured stroke q, its Savitzky-Golay
//     derivatives qdot, qddot, and the charge Q = C(q) v (quasi-static port, r C ~ us) or Q from
//     the integrated current,
//        F_m(q, qdot) = dH_s/dq + b(q) qdot                      (model, eqs. 6, 7, 33)
//        F_e          = -m qddot - dH_c/dq - m g                  (measured, eqs. 8, 13, 14)
//     and the residual is F_m - F_e on samples away from the rest stop (where an unknown
//     contact force acts). (The paper writes F_e = pdot - dH_c/dq - m g; with eq. (14)
//     pdot = -dH/dq - b p/m the consistent sign is the one above.) Cheap and almost linear in
//     the coefficients, so it carries the multi-start.
//  2. Output-error fit: simulate the model with the measured voltage (quasi_static.hpp) and fit
//     the measured q (and optionally i), starting from the best force fit.
// Both use exact gradients: Ceres Jets through the templated model (force fit: directly; output
// error: through the implicit SDIRK integrator). Residuals are weighted by the estimated noise
// of each channel and experiment, so several experiments (masses, voltages) are fitted at once.
//
// Uncertainty: ceres::Covariance of the final stage, scaled by the reduced chi-square when it
// exceeds 1 (model error) and by the integrated autocorrelation time of the residuals (coloured
// errors), so that the standard errors stay honest. Parameters whose columns of the Jacobian are
// (numerically) linear combinations of the others are reported as not identifiable.
#pragma once

#include <Eigen/Dense>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "hasel/identify/experiment_data.hpp"
#include "hasel/identify/parameters.hpp"
#include "hasel/identify/quasi_static.hpp"
#include "hasel/model/params.hpp"

namespace hasel::identify {

enum class ChargeSource {
  kVoltage,  ///< Q = C(q) v_monitor (quasi-static electrical port)
  kCurrent,  ///< Q = integral of the offset-corrected current, detrended
};

struct Progress {
  std::string stage;   ///< "force" or "output-error"
  int start = 0;       ///< multi-start index (0-based)
  int starts = 1;
  int iteration = 0;
  double cost = 0;     ///< Ceres cost (1/2 sum of squared weighted residuals)
  double elapsed_s = 0;
};

struct IdentifyOptions {
  std::optional<ParamSpecs> specs;  ///< default: default_specs(initial)
  bool force_stage = true;
  bool output_error_stage = true;
  bool fit_current = false;         ///< output error also fits i (needs a trustworthy monitor)
  ChargeSource charge = ChargeSource::kVoltage;
  int starts = 6;                   ///< multi-start count of the first stage
  double start_spread = 0.5;        ///< starts: free values times U(1 - s, 1 + s)
  unsigned seed = 1;
  int max_iterations = 100;
  int num_threads = 2;
  QuasiStaticOptions integrator;
  std::function<void(const Progress&)> progress;  ///< called every iteration
};

struct ParameterEstimate {
  Param id;
  std::string name;
  bool free = false;
  double start = 0;
  double value = 0;
  double sigma = 0;           ///< standard error (SI); inf when not identifiable; 0 when fixed
  bool identifiable = true;
  std::string note;
};

struct ExperimentFit {
  std::string source;
  double mass_kg = 0;
  std::size_t samples = 0;
  std::size_t masked = 0;     ///< working-rate samples with no usable q
  double fit_force = 0;       ///< % (force fit, eq. 33 residual)
  double fit_q = 0;           ///< % (output error, position)
  double fit_i = 0;           ///< % (output error, current)
};

struct StageReport {
  std::string name;
  int starts = 0;
  int iterations = 0;
  double initial_cost = 0, final_cost = 0;
  double time_s = 0;
  std::size_t residuals = 0;
  int jacobian_evaluations = 0, residual_evaluations = 0;
  double jacobian_time_s = 0, residual_time_s = 0, linear_solver_time_s = 0;
};

struct IdentifyResult {
  model::ModelParams params;                 ///< the estimate (fixed values unchanged)
  std::vector<ParameterEstimate> estimates;  ///< all kNumParams, in Param order
  std::vector<Param> free_ids;
  Eigen::MatrixXd covariance;                ///< free x free, SI units
  Eigen::MatrixXd correlation;
  double chi2_reduced = 0;                   ///< of the final stage
  double autocorrelation_time = 1;           ///< applied to the covariance
  std::vector<ExperimentFit> fits;
  std::vector<StageReport> stages;
  std::vector<std::string> notes;
  double total_time_s = 0;
};

/// Runs the configured stages. Throws std::invalid_argument on an empty data set or no free
/// parameter.
IdentifyResult identify(const std::vector<PreparedExperiment>& experiments,
                        const model::ModelParams& initial, const IdentifyOptions& options = {});

/// F_e (measured) and F_m (model) on the force-fit samples of one experiment [N].
struct ForceSeries {
  std::vector<double> F_e, F_m;
  std::vector<std::uint8_t> valid;
};
ForceSeries force_series(const model::ModelParams& params, const PreparedExperiment& e,
                         ChargeSource charge = ChargeSource::kVoltage);

/// Fit % of a parameter set on one experiment: force, q and i (output error).
ExperimentFit evaluate_fit(const model::ModelParams& params, const PreparedExperiment& e,
                           const QuasiStaticOptions& integrator = {},
                           ChargeSource charge = ChargeSource::kVoltage);

/// Gradient of the output-error cost (1/2 sum r^2, q channel weighted by 1/sigma_q) with
/// respect to the free parameters (SI), exact (Jets) or by central finite differences with
/// relative step `fd_step`; used by the benchmark and the tests.
std::vector<double> output_error_gradient(const std::vector<PreparedExperiment>& experiments,
                                          const model::ModelParams& params,
                                          const std::vector<Param>& free_ids, bool exact,
                                          double fd_step = 1e-6,
                                          const QuasiStaticOptions& integrator = {});

}  // namespace hasel::identify
