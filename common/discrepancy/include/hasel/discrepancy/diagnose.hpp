// The discrepancy workflow: simulate the nominal model with the measured voltage, locate where
// the residuals sit (regimes, residual tests), name the effect of the catalogue that explains
// them (fit nominal + effect, rank by BIC + held-out chi-square), add it to the model file, show.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "hasel/discrepancy/augmented.hpp"
#include "hasel/discrepancy/effects.hpp"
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
  int max_iterations = 40;
  int optimise_starts = 2;      ///< best screened starts that are optimised
  int num_threads = 2;
  double decisive = 10.0;       ///< score improvement over the baseline to call evidence decisive
  double margin = 10.0;         ///< and over the runner-up (also >= 10 % of the best's excess chi2)
  double explained = 0.8;       ///< fraction of the excess chi-square the effect must remove
  double noise_tolerance = 0.1; ///< chi2_red <= 1 + max(this, 5 sqrt(2/n)): consistent with noise
  double ljung_box_z = 4.0;     ///< and the Ljung-Box statistic below this many sigmas
  std::function<void(const std::string&)> progress;
};

/// Residual statistics of one channel over one regime.
struct RegimeStats {
  std::string regime;  ///< rising, falling, holding, zero_after, rest
  std::size_t n = 0;
  double rms_q = 0, mean_q = 0, rms_i = 0, mean_i = 0;  ///< SI
  double rms_q_sigma = 0, rms_i_sigma = 0;               ///< in noise sigmas
};

struct ResidualTests {
  double ljung_box_Q = 0;  int ljung_box_lags = 20;  double ljung_box_z = 0;
  double corr_V = 0, corr_dVdt = 0;             ///< lag-0 correlation of the q residual
  double corr_V_max = 0, corr_dVdt_max = 0;     ///< max |corr| over +-0.2 s
  double lag_V_s = 0, lag_dVdt_s = 0;
  double hold_drift_m_per_s = 0;                ///< mean |slope| of the residual in holds
  double hold_drift_sigma = 0;                  ///< drift over a hold in noise sigmas (mean)
  double loop_area = 0;                         ///< closed integral of r_q dV / (range r range V)
  double corr_i_V = 0;                          ///< current residual vs V
};

struct ChannelFit {
  double fit_q = 0, fit_i = 0;                  ///< fit %
  double ceiling_q = 0, ceiling_i = 0;          ///< fit % the noise alone allows
  double chi2_q = 0, chi2_i = 0;
  std::size_t n_q = 0, n_i = 0;
};

struct ExperimentReport {
  std::string source;
  bool holdout = false;
  double sigma_q = 0, sigma_i = 0;
  ChannelFit nominal, augmented;
  std::vector<RegimeStats> regimes;  ///< of the nominal residual
  ResidualTests tests;               ///< of the nominal residual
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
  int k = 0;                         ///< free parameters
  double chi2_fit = 0, chi2_holdout = 0;
  double aic = 0, bic = 0, score = 0;  ///< score = BIC(fit) + chi2(holdout)
  double delta_score = 0;              ///< baseline score - score (positive: better)
  double explained = 0;                ///< fraction of the baseline's excess chi2 removed
  double seconds = 0;
  EffectParams fitted;
  model::ModelParams nominal_params;
};

struct Diagnosis {
  std::string verdict;                 ///< no_discrepancy | named | ambiguous | unexplained
  std::vector<std::string> effects;    ///< named effects (in round order)
  std::vector<std::string> top;        ///< top candidates (ambiguous)
  std::string suggestion;              ///< experiment that tells them apart / where it sits
  EffectParams effect_params, effect_sigma;
  model::ModelParams nominal_params;   ///< (refitted when refit_nominal is set)
  std::vector<CandidateResult> candidates;  ///< every round's evidence table
  std::vector<ExperimentReport> experiments;
  double baseline_chi2_fit = 0, baseline_chi2_holdout = 0, baseline_score = 0;
  std::size_t n_fit = 0, n_holdout = 0;
  std::vector<std::string> notes;
  double seconds = 0;
};

/// Runs the whole workflow. The nominal model's own `effects` are the baseline.
Diagnosis diagnose(const model::ModelFile& nominal, const std::vector<identify::PreparedExperiment>& fit,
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
/// Regime of each sample: 0 rest, 1 rising, 2 falling, 3 holding, 4 zero after actuation.
std::vector<int> segment_regimes(const std::vector<double>& t, const std::vector<double>& v);

/// Synthetic record for tests and the benchmark: nominal + effects, `profile` 0 = steps (two
/// levels with long holds), 1 = biased sines at two frequencies; truth integrated with 8
/// substeps; white noise on q and i.
io::Experiment synthetic_record(const model::ModelParams& truth, const EffectParams& effects,
                                double mass_kg, int profile, double duration_s, double rate_Hz,
                                double volts, double q_noise_m, double i_noise_A, unsigned seed);

}  // namespace hasel::discrepancy
