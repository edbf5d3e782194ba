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
  std::string stage;  ///< "force" or "output-error"
  int start = 0;      ///< multi-start index (0-based)
  int starts = 1;
  int iteration = 0;
  double cost = 0;  ///< Ceres cost (1/2 sum of squared weighted residuals)
  double elapsed_s = 0;
};

/// How the electrical port is identified from the current channel (see README "Electrical
/// port"). The measured current is modelled as
///   i_meas = g [ d(C(q) V)/dt ] + C_par dV/dt + G_leak V + i_0,e
/// with g the current monitor's gain relative to its nominal calibration, C(q) the actuator's
/// capacitance (eqs. 9-11, scaled by eps_r), C_par a constant parallel capacitance (cable,
/// amplifier output: it carries current but makes no force, dC_par/dq = 0), G_leak a leakage
/// conductance, and i_0,e a residual monitor offset per file. With measured q, qdot, V, Vdot
/// this is linear in (g eps_r, C_par, G_leak, i_0,e): solved by linear least squares.
enum class PortMode {
  kNone,     ///< current not used for the port (eps_r as in the model file)
  kCurrent,  ///< eps_r from the current with the monitor gain g = 1 (nominal), then fixed for
             ///< the mechanics (default)
  kJoint,    ///< eps_r free in the mechanical fits; g = (g eps_r)_current / eps_r reported
};

struct PortEstimate {
  bool fitted = false;
  double g_eps_r = 0;  ///< product g eps_r from the current [-]
  double g_eps_r_sigma = 0;
  double eps_r = 0;  ///< used by the mechanics
  double gain = 1;   ///< monitor gain g (1 when assumed)
  bool gain_assumed = true;
  double C_par_F = 0, C_par_sigma = 0;
  double G_leak_S = 0, G_leak_sigma = 0;
  std::vector<double> offset_A;  ///< i_0,e per experiment (after prepare's median offset)
  std::vector<double> fit_i;     ///< current fit per experiment with measured q [%]
  std::size_t samples = 0;
};

struct IdentifyOptions {
  std::optional<ParamSpecs> specs;  ///< default: default_specs(initial)
  /// Stiffness and damping parametrised by their end-of-range values, bounded: every estimate
  /// is passive (b >= 0) and has k > 0 on the whole stroke range (parameters.hpp, FreeSet).
  bool admissible = true;
  PortMode port = PortMode::kCurrent;
  /// Output error fits a baseline drift q_meas = q_model + d0 + d1 (t - t0) per experiment
  /// (the laser's creeping baseline), started from the rest-sample estimate of prepare.
  bool fit_drift = true;
  /// Output error splits each record at rest intervals (voltage ~0 for >= rest_split_s, the
  /// model pinned at the rest stop): independent segments, evaluated in parallel.
  bool split_at_rest = true;
  double rest_split_s = 1.0;
  /// Reduce to an identifiable set: while a free parameter's relative standard error exceeds
  /// max_relative_sigma (or it lies in a null direction), fix the worst one at its estimate
  /// and refit the final stage. Each step is recorded in IdentifyResult::reductions.
  bool reduce = false;
  double max_relative_sigma = 0.2;
  int max_reductions = 10;
  bool force_stage = true;
  bool output_error_stage = true;
  bool fit_current = false;  ///< output error also fits i (needs a trustworthy monitor)
  ChargeSource charge = ChargeSource::kVoltage;
  int starts = 6;             ///< multi-start count of the first stage
  double start_spread = 0.5;  ///< starts: free values times U(1 - s, 1 + s)
  unsigned seed = 1;
  int max_iterations = 100;
  int num_threads = 2;
  QuasiStaticOptions integrator;
  /// When A is not an unknown, the geometry (eq. 5 inverse, C(q)) is solved in double and
  /// lifted to the Jets (fixed_geometry.hpp): once per measured sample in the force fit, at
  /// each simulated stroke in the output error. Same values and exact derivatives; false
  /// evaluates it in the Jet type at every call (the reference for bench_identify).
  bool reuse_geometry = true;
  /// With bounds, Ceres follows a step that leaves the box by a line search along the
  /// projected step; quadratic interpolation there needs only costs, the cubic one (false) a
  /// full Jacobian at every trial point. Off by default: with it on, the synthetic round trip
  /// (IdentifySynthetic) stopped with its damping coefficients 10 standard errors off.
  bool cost_only_line_search = false;
  std::function<void(const Progress&)> progress;  ///< called every iteration
};

struct ParameterEstimate {
  Param id;
  std::string name;
  bool free = false;
  double start = 0;
  double value = 0;
  double sigma = 0;  ///< standard error (SI); inf when not identifiable; 0 when fixed
  bool identifiable = true;
  std::string note;
  std::string fixed_reason;  ///< set when the reduction fixed it
};

struct DriftEstimate {
  double offset_m = 0, rate_m_per_s = 0;  ///< q_meas - q_model = d0 + d1 (t - t0)
  double offset_sigma = 0, rate_sigma = 0;
  double rest_offset_m = 0, rest_rate_m_per_s = 0;  ///< prepare's estimate from rest samples
  bool fitted = false;
};

struct ExperimentFit {
  std::string source;
  double mass_kg = 0;
  std::size_t samples = 0;
  std::size_t masked = 0;  ///< working-rate samples with no usable q
  double fit_force = 0;    ///< % (force fit, eq. 33 residual)
  double fit_q = 0;        ///< % (output error, position)
  double fit_i = 0;        ///< % (output error, current; with the port model if fitted)
  double rms_q_m = 0;      ///< rms of q - qhat on valid samples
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
  Eigen::MatrixXd covariance;  ///< free x free, SI units
  Eigen::MatrixXd correlation;
  double chi2_reduced = 0;          ///< of the final stage
  double autocorrelation_time = 1;  ///< applied to the covariance
  std::vector<ExperimentFit> fits;
  std::vector<DriftEstimate> drifts;  ///< per experiment (output error)
  PortEstimate port;
  std::vector<std::string> active_constraints;  ///< bounds active at the optimum
  std::vector<std::string> reductions;          ///< "fixed <name> at <value>: <reason>"
  std::vector<std::pair<std::string, std::string>> correlated;  ///< |rho| > 0.9 pairs
  std::vector<double> correlated_rho;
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

/// Fit % of a parameter set on one experiment: force, q and i (output error). With `drift`,
/// the model's q is compared after adding the baseline drift; with `port` the current is
/// compared through the port model (gain, C_par, G_leak, offset `port_offset_A`).
ExperimentFit evaluate_fit(const model::ModelParams& params, const PreparedExperiment& e,
                           const QuasiStaticOptions& integrator = {},
                           ChargeSource charge = ChargeSource::kVoltage,
                           const DriftEstimate* drift = nullptr, const PortEstimate* port = nullptr,
                           double port_offset_A = 0.0);

/// The electrical port from the current channel (PortEstimate, linear least squares over all
/// experiments with the measured q). `params.eps_r` is the reference of g eps_r.
PortEstimate fit_port(const std::vector<PreparedExperiment>& experiments,
                      const model::ModelParams& params);

/// One evaluation of the output-error cost (1/2 sum r^2) as identify() builds it with options
/// `o` (free set, drift, splits, threads), with or without the Jacobian; for the benchmark.
double output_error_cost(const std::vector<PreparedExperiment>& experiments,
                         const model::ModelParams& params, const IdentifyOptions& o,
                         bool with_jacobian);

/// The same for the force fit (first-guess weights 1 / (1 % of m g) per experiment).
double force_fit_cost(const std::vector<PreparedExperiment>& experiments,
                      const model::ModelParams& params, const IdentifyOptions& o,
                      bool with_jacobian);

/// Gradient of the output-error cost (1/2 sum r^2, q channel weighted by 1/sigma_q) with
/// respect to the free parameters (SI), exact (Jets) or by central finite differences with
/// relative step `fd_step`; used by the benchmark and the tests.
std::vector<double> output_error_gradient(const std::vector<PreparedExperiment>& experiments,
                                          const model::ModelParams& params,
                                          const std::vector<Param>& free_ids, bool exact,
                                          double fd_step = 1e-6,
                                          const QuasiStaticOptions& integrator = {});

}  // namespace hasel::identify
