// The discrepancy workflow: simulate the nominal model with the measured voltage, locate where
// the residuals sit (regimes, residual tests), name the effect of the catalogue that explains
// them (fit nominal + effect, rank by BIC + held-out chi-square), add it to the model file, show.
#pragma once

#include <functional>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "hasel/discrepancy/augmented.hpp"
#include "hasel/discrepancy/effects.hpp"
#include "hasel/discrepancy/fit_rate.hpp"
#include "hasel/identify/experiment_data.hpp"
#include "hasel/identify/parameters.hpp"
#include "hasel/model/model_file.hpp"

namespace hasel::discrepancy {

struct DiagnoseOptions {
  bool use_current = true;                     ///< fit and test the current channel too
  std::vector<identify::Param> refit_nominal;  ///< nominal parameters refitted with each effect
  std::vector<Effect> candidates;              ///< empty: the whole catalogue
  int max_rounds = 2;                          ///< a second round looks for a second effect
  AugOptions integrator;
  FitRateOptions fit_rate;  ///< the rate the records are fitted at (auto by default)
  int max_iterations = 40;
  int optimise_starts = 2;    ///< best screened starts that are optimised (finalists)
  int screen_iterations = 6;  ///< first pass: iterations from the best start, every candidate
  int finalists = 3;          ///< candidates optimised fully (best first-pass scores)
  int num_threads = 2;        ///< candidates fitted in parallel
  double decisive = 10.0;     ///< score improvement over the baseline to call evidence decisive
  double margin = 10.0;       ///< and over the runner-up (also >= 10 % of the best's excess chi2)
  /// Every channel votes (stages::channel_vote): of two finalists that explain the same channel,
  /// the channel where one's signature is absent decides between them.
  bool channel_vote = true;
  double vote_share = 0.3;       ///< share of a channel's excess that counts as explaining it
  double explained = 0.8;        ///< fraction of the excess chi-square the effect must remove
  double noise_tolerance = 0.1;  ///< chi2_red <= 1 + max(this, 5 sqrt(2/n)): consistent with noise
  double ljung_box_z = 4.0;      ///< and the Ljung-Box statistic below this many sigmas
  double ljung_box_min_rho = 0.03;  ///< (or the rms autocorrelation of lags 1..20 below this)
  /// and no structure the residual tests find: correlation with V or dV/dt (z = |corr| sqrt n
  /// above `corr_z` and |corr| above `corr_min`), drift in holds (hold_drift_z above `drift_z`
  /// and the mean drift over a hold above `drift_min_sigma` sigmas), a loop against V
  /// (loop_area_z above `loop_z` and |loop_area| above `loop_min`).
  double corr_z = 4.5, corr_min = 0.1;
  double drift_z = 4.0, drift_min_sigma = 0.5;
  double loop_z = 4.0, loop_min = 0.02;
  /// Practical significance: an effect is named only if its contribution to the prediction
  /// (the fitted model with and without it) exceeds, on some channel of some record, in rms,
  /// the largest of `min_contribution_sigma` noise sigmas, the sensor resolution (the
  /// quantisation step found in the data) and the user's tolerance on that channel; and if no
  /// parameter is within its engineering tolerance of the nominal value (EffectParamInfo).
  double min_contribution_sigma = 0.5;
  double tolerance_q_m = 0, tolerance_i_A = 0;
  /// The resolution is never taken below this fraction of the channel's span in the record
  /// (a 14-bit sensor; what makes noise-free simulator output diagnosable).
  double min_relative_resolution = 1e-4;
  /// Identifiability: never named with a parameter within `bound_sigmas` standard errors of a
  /// bound (or at it), or with a relative standard error above `max_rel_se`.
  double bound_sigmas = 2.0, max_rel_se = 0.3;
  /// What is left once named must be consistent with the noise on every channel, fit and held
  /// out: chi2/n <= 1 + max(remainder_tolerance, 5 sqrt(2/n)); otherwise a further round, or
  /// `unexplained`.
  double remainder_tolerance = 0.5;
  /// Load changes per experiment, keyed by PreparedExperiment::source (segmentation only: the
  /// quasi-static simulator runs each record with its one mass).
  std::map<std::string, std::vector<LoadEvent>> load_events;
  /// Intervals (t of the row before, t of the row after) [s] of rows a record lacked and that
  /// were filled by interpolation (repair_gaps, gaps.hpp), keyed by source: the fit samples
  /// whose averaging windows touch one are masked in q and i (their values are not data).
  std::map<std::string, std::vector<std::pair<double, double>>> filled_gaps;
  /// Records (by source) whose V is held between samples (sidecar "v_between_samples":
  /// "hold", AugOptions::input_hold): simulated so and fitted at their loaded rate.
  std::set<std::string> input_hold;
  /// What was done to the data before the diagnosis (the gap repair): the report's notes.
  std::vector<std::string> data_notes;
  std::function<void(const std::string&)> progress;
};

/// Statistics of the nominal q residual over one interval of constant load.
struct LoadSegment {
  double t_begin_s = 0, t_end_s = 0, mass_kg = 0;
  std::size_t n = 0;
  double rms_q = 0, mean_q = 0, rms_q_sigma = 0;
};

/// Residual statistics of one channel over one regime.
struct RegimeStats {
  /// rising, falling, holding, zero_after, rest, load_change (one per sample), and the
  /// frequency bands low_frequency, high_frequency (overlapping them; frequency_bands()).
  std::string regime;
  std::size_t n = 0;
  double rms_q = 0, mean_q = 0, rms_i = 0, mean_i = 0;  ///< SI
  double rms_q_sigma = 0, rms_i_sigma = 0;              ///< in noise sigmas
};

struct ResidualTests {
  double ljung_box_Q = 0;
  int ljung_box_lags = 20;
  double ljung_box_z = 0;
  double ljung_box_rho_rms = 0;              ///< rms autocorrelation over the lags
  double corr_V = 0, corr_dVdt = 0;          ///< lag-0 correlation of the q residual
  double corr_V_max = 0, corr_dVdt_max = 0;  ///< max |corr| over +-0.2 s
  double lag_V_s = 0, lag_dVdt_s = 0;
  double hold_drift_m_per_s = 0;         ///< mean |slope| of the residual in holds
  double hold_drift_sigma = 0;           ///< drift over a hold in noise sigmas (mean)
  double hold_drift_z = 0;               ///< (sum of squared slope z-scores - H)/sqrt(2H)
  double loop_area = 0;                  ///< closed integral of r_q dV / (range r range V)
  double loop_area_z = 0;                ///< |closed integral| / its white-noise sd
  double corr_V_z = 0, corr_dVdt_z = 0;  ///< |max corr| sqrt(n): sigmas of the null
  double corr_i_V = 0;                   ///< current residual vs V
};

struct ChannelFit {
  double fit_q = 0, fit_i = 0;          ///< fit %
  double ceiling_q = 0, ceiling_i = 0;  ///< fit % the noise alone allows
  double chi2_q = 0, chi2_i = 0;
  std::size_t n_q = 0, n_i = 0;
};

struct ExperimentReport {
  std::string source;
  bool holdout = false;
  double native_rate_Hz = 0, fit_rate_Hz = 0;  ///< the diagnosis works at the fit rate
  double masked_fraction = 0;                  ///< samples masked by the rate validation
  std::vector<std::string> noise_failures;     ///< which noise-consistency tests failed
  double sigma_q = 0, sigma_i = 0;
  double resolution_q = 0, resolution_i = 0;  ///< quantisation step found in the data (0: none)
  ChannelFit nominal, augmented;
  std::vector<RegimeStats> regimes;        ///< of the nominal residual
  std::vector<LoadSegment> load_segments;  ///< one per constant-load interval (with load events)
  ResidualTests tests;                     ///< of the nominal residual
  bool consistent_with_noise = false;
  // Series for plots.
  std::vector<double> t, v, q, i, q_nom, i_nom, q_aug, i_aug;
  std::vector<std::uint8_t> q_valid;
};

struct ParamValue {
  std::string name;
  double value = 0, sigma = 0, truth_hint = 0;
};

struct CandidateResult {
  std::string effect;
  int round = 1;
  std::vector<ParamValue> params;
  int k = 0;  ///< free parameters
  double chi2_fit = 0, chi2_holdout = 0;
  double aic = 0, bic = 0, score = 0;  ///< score = BIC(fit) + chi2(holdout)
  double delta_score = 0;              ///< baseline score - score (positive: better)
  double explained = 0;                ///< fraction of the excess chi2 removed, in [0, 1]
  double chi2_q_fit = 0, chi2_i_fit = 0, chi2_q_holdout = 0, chi2_i_holdout = 0;  ///< per channel
  /// Significance of the best candidate of a round (checked only for it): its rms contribution
  /// to the prediction (max over the records) in noise sigmas, and why it was not named.
  bool checked = false, practical = true, identifiable = true, remainder_ok = true;
  double contribution_q_sigma = 0, contribution_i_sigma = 0;
  std::vector<std::string> notes;
  double seconds = 0;
  bool finalist = true;  ///< fully optimised (false: first pass only)
  int iterations = 0;
  EffectParams fitted;
  model::ModelParams nominal_params;
};

struct Diagnosis {
  std::string verdict;               ///< no_discrepancy | named | ambiguous | unexplained
  std::vector<std::string> effects;  ///< named effects (in round order)
  std::vector<std::string> top;      ///< top candidates (ambiguous)
  std::string suggestion;            ///< experiment that tells them apart / where it sits
  EffectParams effect_params, effect_sigma;
  model::ModelParams nominal_params;        ///< (refitted when refit_nominal is set)
  std::vector<CandidateResult> candidates;  ///< every round's evidence table
  std::vector<ExperimentReport> experiments;
  double baseline_chi2_fit = 0, baseline_chi2_holdout = 0, baseline_score = 0;
  std::size_t n_fit = 0, n_holdout = 0;
  std::vector<std::string> notes;
  double seconds = 0;
};

/// Runs the whole workflow. The nominal model's own `effects` are the baseline.
Diagnosis diagnose(const model::ModelFile& nominal,
                   const std::vector<identify::PreparedExperiment>& fit,
                   const std::vector<identify::PreparedExperiment>& holdout,
                   const DiagnoseOptions& opt = {});

/// The augmented model file: nominal + every named effect with its identified parameters.
model::ModelFile augmented_model(const model::ModelFile& nominal, const Diagnosis& d);

nlohmann::json report_json(const Diagnosis& d);
std::string report_markdown(const Diagnosis& d);
/// Writes report.json, report.md, augmented_model.json (when named) and one SVG per experiment.
void write_report(const model::ModelFile& nominal, const Diagnosis& d, const std::string& dir);

/// Residual analysis of one series (exposed for tests).
ResidualTests residual_tests(const std::vector<double>& t, const std::vector<double>& v,
                             const std::vector<double>& rq, const std::vector<double>& ri,
                             const std::vector<std::uint8_t>& valid, double sigma_q,
                             const std::vector<int>& regime);
/// Regime of each sample: 0 rest, 1 rising, 2 falling, 3 holding, 4 zero after actuation,
/// 5 load_change (the `load_window_s` after each load event, whatever the voltage does).
std::vector<int> segment_regimes(const std::vector<double>& t, const std::vector<double>& v,
                                 const std::vector<LoadEvent>& loads = {},
                                 double load_window_s = 1.0);

/// Frequency content of the voltage around each sample: 0 none (V flat over the window, or
/// moving by less than 2 % of full scale rms), 1 low, 2 high (the effective frequency
/// f = rms(dV/dt) / (2 pi rms(V - mean V)) over a centred window of `window_s` below / at or
/// above `split_Hz`; a sine of frequency f0 gives f0, a ramp of duration T about 0.28 / T).
std::vector<int> frequency_bands(const std::vector<double>& t, const std::vector<double>& v,
                                 double split_Hz = 2.0, double window_s = 1.0);

/// Load changes of a record: where its `load_mass_kg` column changes value, else the sidecar's
/// `load_changes` array ([{"t_s": .., "load_mass_kg": ..}], the form of the scenario files).
std::vector<LoadEvent> load_events(const io::Experiment& e);

/// Voltage profiles of the synthetic records (index = `profile`): 0 steps (two trapezoid levels,
/// long holds), 1 sines (biased, 1 then 2 Hz), 2 single-step, 3 staircase (5 levels up and
/// down), 4 triangle (two slow periods), 5 chirp (0.5 -> 5 Hz), 6 random-steps (levels and
/// ramps drawn from `seed`, off the sample grid), 7 slow-step (one level, 1 s ramps).
const std::vector<std::string>& synthetic_profile_names();
double synthetic_voltage(int profile, double t_s, double duration_s, double volts, unsigned seed);

/// Synthetic record for tests and the benchmark: nominal + effects driven by a profile above;
/// the truth integrated on a 4x finer grid (q sampled as points, i averaged over each sample
/// interval); white noise on q and i. With `loads` the mass changes during the record and the
/// record gets a load_mass_kg column (the form hasel experiment and hasel export write).
io::Experiment synthetic_record(const model::ModelParams& truth, const EffectParams& effects,
                                double mass_kg, int profile, double duration_s, double rate_Hz,
                                double volts, double q_noise_m, double i_noise_A, unsigned seed,
                                const std::vector<LoadEvent>& loads = {});

}  // namespace hasel::discrepancy
