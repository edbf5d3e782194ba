// The stages of the discrepancy workflow (diagnose.hpp), each a function in its own file with a
// small value type passed to the next:
//
//   load    (load.cpp)    the records at their fit rate and the baseline fit      -> Baseline
//   locate  (locate.cpp)  regimes and residual tests of the baseline residuals    -> Location
//   screen  (screen.cpp)  every candidate's starts, first pass, the finalists     -> Round
//   fit     (fit.cpp)     the finalists optimised to convergence                  -> Round
//   decide  (decide.cpp)  rank the evidence, name / ambiguous / stop; the verdict -> Decision
//           (significance.cpp) does the best candidate matter, is it determined     -> Significance
//   augment (augment.cpp) add the named effect; augmented predictions and model  -> State
//   report  (report.cpp)  report.json, report.md, SVGs
//
// The optimisation machinery the stages share (the problem, chi-square, Ceres solve, standard
// errors) is in problem.cpp. diagnose() (diagnose.cpp) is the composition.
#pragma once

#include <chrono>
#include <cmath>
#include <functional>
#include <mutex>
#include <string>
#include <utility>
#include <vector>

#include "hasel/discrepancy/diagnose.hpp"

namespace hasel::discrepancy::stages {

/// One free parameter of a fit: a nominal parameter (refit) or an effect parameter.
struct FreeP {
  bool nominal = false;
  identify::Param nid{};
  EffectParamId eid{};
  double lo = -INFINITY, hi = INFINITY, scale = 1;
  std::string name;  ///< "v.theta0", "charge_retention.kappa", ...
};

/// Records, base model and free parameters of one fit (z = value / scale per free parameter).
struct Problem {
  std::vector<FitRecord> fit, hold;
  model::ModelParams base_p;
  EffectParams base_e;
  std::vector<FreeP> fp;
  bool use_current = true;
  AugOptions integ;
};

struct Chi2 {
  double q = 0, i = 0;
  std::size_t nq = 0, ni = 0;
  double total() const { return q + i; }
  std::size_t n() const { return nq + ni; }
};

struct FitOut {
  std::vector<double> z, sigma;  ///< scaled values, SI standard errors
  Chi2 fit, hold;
  double cost = INFINITY;  ///< chi2 on the fit data
  int iterations = 0;
};

/// Timestamped progress lines (thread safe).
class Progress {
 public:
  explicit Progress(std::function<void(const std::string&)> sink);
  void operator()(const std::string& s) const;
  double seconds() const;

 private:
  std::function<void(const std::string&)> sink_;
  std::chrono::steady_clock::time_point t0_;
  mutable std::mutex m_;
};

// ---- problem.cpp: shared machinery -----------------------------------------------------------

/// base_p / base_e with the free parameters set from z.
void apply(const Problem& P, const double* z, model::ModelParams& p, EffectParams& e);
AugTrajectory<double> simulate(const Problem& P, const FitRecord& d, const double* z);
/// Chi-square (q and, with use_current, i) over a set of records; 1e300 when not finite.
Chi2 chi2_of(const Problem& P, const std::vector<FitRecord>& set, const double* z);
/// Chi-square of every start (one double simulation each), best first.
std::vector<std::pair<double, std::size_t>> screen_starts(
    const Problem& P, const std::vector<std::vector<double>>& starts);
/// Bounded Levenberg-Marquardt from z (in place); returns chi2 at the end.
double optimise(const Problem& P, std::vector<double>& z, int max_iterations, int threads,
                int* iterations);
/// Chi-square on fit and held-out data and standard errors ((J^T J)^-1 scaled by max(1, chi2_red)).
FitOut finish(const Problem& P, const std::vector<double>& z);
/// Screen the starts, optimise the best `opt.optimise_starts`, finish.
FitOut run_fit(const Problem& P, const std::vector<std::vector<double>>& starts,
               const DiagnoseOptions& opt);
/// The scaled vector of the free parameters' current values.
std::vector<double> z_of(const std::vector<FreeP>& fp, const model::ModelParams& p,
                         const EffectParams& e);
/// The free parameters of one effect (bounds and scales of the catalogue).
std::vector<FreeP> effect_free_params(Effect e);
/// Runs fn(k) for k in [0, n) on `threads` threads.
void parallel_for(std::size_t n, int threads, const std::function<void(std::size_t)>& fn);
/// chi2 / n <= 1 + max(noise_tolerance, 5 sqrt(2 / n)).
bool noise_consistent(double chi2, std::size_t n, const DiagnoseOptions& opt);

// ---- load.cpp ----------------------------------------------------------------------------------

/// The problem of the nominal model: records at their fit rate, the refit parameters, the
/// baseline fit and the sizes every later decision is measured against.
struct Baseline {
  Problem P;                       ///< base_p = the (refitted) baseline, fp = nominal_fp
  std::vector<FreeP> nominal_fp;   ///< nominal parameters refitted with every candidate
  std::vector<Effect> candidates;  ///< the options' list, or the whole catalogue
  FitOut fit;                      ///< the baseline fit (z over nominal_fp)
  model::ModelParams params;       ///< baseline nominal parameters
  EffectParams effects;            ///< the model file's own effects
  double lnn = 0;                  ///< ln(n_fit) of the BIC
  double chi2_total = 0;           ///< fit + held out
  double n_total = 0;              ///< samples, fit + held out
  double excess_floor = 0;         ///< sqrt(2 n_total): the least excess chi2 to explain
  double score = 0;                ///< BIC(fit) + chi2(held out)
  /// What the sampling of the input alone leaves with the baseline model, per channel, fit and
  /// held out (input_sampling_floor): the remainder once named is measured against the noise
  /// plus this.
  Chi2 input_floor_fit, input_floor_hold;
};

/// Current with an offset taken from quiet samples at ~0 V only.
std::vector<double> corrected_current(const identify::PreparedExperiment& e);
Baseline load(const model::ModelFile& nominal, const std::vector<identify::PreparedExperiment>& fit,
              const std::vector<identify::PreparedExperiment>& holdout, const DiagnoseOptions& opt,
              const Progress& say);

// ---- locate.cpp --------------------------------------------------------------------------------

/// Nominal pass of one record: series, channel fits, regimes, bands, load segments, residual
/// tests and the failed noise tests.
ExperimentReport locate_record(const Problem& P, const FitRecord& d, bool holdout,
                               const std::vector<double>& z, const DiagnoseOptions& opt);
/// The noise-consistency tests of one record that fail (chi2, ljung_box, corr_V, ...).
std::vector<std::string> noise_failures(const ChannelFit& nominal, const ResidualTests& T,
                                        const DiagnoseOptions& opt);
ChannelFit channel_fit(const FitRecord& d, const AugTrajectory<double>& tr, bool use_current);

struct Location {
  std::vector<ExperimentReport> experiments;  ///< fit records first, then held out
  bool consistent = false;  ///< total chi2 and every record's residual tests consistent with noise
};
Location locate(const Baseline& B, const DiagnoseOptions& opt, const Progress& say);

// ---- augment.cpp: the model so far -------------------------------------------------------------

/// The model the next round builds on: baseline + the effects named so far.
struct State {
  std::vector<FreeP> fp;  ///< nominal refit + the named effects' parameters (stay free)
  std::vector<double> z;
  model::ModelParams p;
  EffectParams e;
  double score = 0, chi2 = 0;  ///< of this model (fit + held out)
  Chi2 fit, hold;              ///< per channel
  bool remainder_ok = true;    ///< what is left is consistent with the noise on every channel
  std::string remainder_why;   ///< the channels where it is not
  std::vector<Effect> named;
  EffectParams sigma;  ///< standard errors of the named effects' parameters
};
State initial_state(const Baseline& B);

// ---- significance.cpp --------------------------------------------------------------------------

/// Excess chi-square over the noise, summed over the channels (each channel's excess >= 0, so
/// a channel fitted below its noise cannot hide another's excess).
double excess_of(const Chi2& fit, const Chi2& hold);
/// max(0, before - after) / max(before, floor): in [0, 1] by construction.
double explained_fraction(double excess_before, double excess_after, double floor);
/// The rms an effect's contribution must exceed on a channel: the largest of
/// opt.min_contribution_sigma sigma, the resolution and the tolerance.
double practical_threshold(double sigma, double resolution, double tolerance,
                           const DiagnoseOptions& opt);
/// The value at which an effect parameter has no effect (1 for the mass scale, else 0).
double neutral_of(EffectParamId id);

struct BoundHit {
  std::string name;
  double value = 0, bound = 0;
  bool upper = false;
};
struct Significance {
  bool practical = true;     ///< contribution above the threshold, parameters beyond tolerance
  bool identifiable = true;  ///< no parameter at a bound, relative standard errors small
  double contribution_q_sigma = 0, contribution_i_sigma = 0;  ///< max over records, rms / sigma
  double contribution_q_m = 0, contribution_i_A = 0;
  std::vector<BoundHit> bounds;
  std::vector<std::string> notes;  ///< why not, in words (with what would decide)
  bool ok() const { return practical && identifiable; }
};
struct Job;
/// Significance of a fitted job's new effect.
Significance significance(const Job& j, const DiagnoseOptions& opt);
/// Every channel, fit and held out: chi2 - floor <= n (1 + max(opt.remainder_tolerance, 5
/// sqrt(2/n))), floor: what the input's sampling alone leaves (input_sampling_floor; 0: none).
bool remainder_consistent(const Chi2& fit, const Chi2& hold, const DiagnoseOptions& opt,
                          std::string* why, const Chi2& floor_fit = {},
                          const Chi2& floor_hold = {});
/// The chi-square the sampling of the input alone leaves, per channel, over a set of records:
/// the model interpolates the measured V linearly between samples, the truth does not (its V
/// kinks between the samples). Estimated from the same model driven by V re-interpolated from
/// every 2nd and every 4th sample: with e_h ~ c h^p, e_h = (p_2h - p_h) / (2^p - 1) and
/// 2^p = |p_4h - p_h| / |p_2h - p_h| - 1 (per record and channel, p in [1, 2]).
Chi2 input_sampling_floor(const Problem& P, const std::vector<FitRecord>& set, const double* z);
/// Every channel of every record: excess rms over the noise (sigma sqrt(chi2/n - 1)) below the
/// practical threshold of that channel.
bool practically_clean(const std::vector<ExperimentReport>& experiments,
                       const DiagnoseOptions& opt);

// ---- screen.cpp --------------------------------------------------------------------------------

/// One candidate of a round: its problem, the grid of starts and the result so far.
struct Job {
  Effect effect{};
  Problem Q;
  std::vector<std::vector<double>> starts;
  std::vector<std::pair<double, std::size_t>> screened;
  std::vector<double> z;
  double chi2 = INFINITY;
  FitOut fo;
  int iterations = 0;
  double seconds = 0;
  bool finalist = false;
};

struct Round {
  int number = 1;
  std::vector<Job> jobs;
  std::vector<std::size_t> finalists;  ///< indices into jobs, best first-pass score first
};

/// The jobs of the candidates not yet in the model: the state's free parameters at their
/// current values, the new effect's start grid.
std::vector<Job> candidate_jobs(const Problem& P, const State& S,
                                const std::vector<Effect>& candidates);
/// First pass (every job: best screened start, opt.screen_iterations) and the finalists.
Round screen(int number, std::vector<Job> jobs, double lnn, const DiagnoseOptions& opt,
             const std::function<void(const Job&, const char*)>& report);

// ---- fit.cpp -----------------------------------------------------------------------------------

/// The finalists optimised to convergence from their first-pass point and the next screened starts.
void fit_finalists(Round& R, const DiagnoseOptions& opt,
                   const std::function<void(const Job&, const char*)>& report);

// ---- decide.cpp --------------------------------------------------------------------------------

/// Evidence of one job against the state it was fitted on.
CandidateResult evidence(const Job& j, int round, const State& S, const Baseline& B);

struct Decision {
  enum Action { kName, kAmbiguous, kStop } action = kStop;
  std::vector<CandidateResult> results;  ///< finalists first, by score
  bool decisive = false, margin_ok = false;
  double total_explained = 0;  ///< of the best, against the baseline
  std::string stop_reason;
  bool insignificant = false;   ///< the best was decisive but does not matter
  bool unidentifiable = false;  ///< the best was decisive but not determined
  std::string vote;             ///< the channel vote that ranked the top two, if any
};
/// The channel vote between two candidates fitted on the same state S: per channel (q, i) the
/// excess chi-square over the noise each removes. When both explain one channel (each at least
/// opt.vote_share of its excess) and the other channel decisively prefers one (a difference
/// above opt.margin and opt.vote_share of that channel's excess), +1 (a) or -1 (b); 0 when no
/// channel decides (or they are complementary: each preferred on its own channel). `why`: the
/// sentence for the report.
int channel_vote(const CandidateResult& a, const CandidateResult& b, const State& S,
                 const DiagnoseOptions& opt, std::string* why = nullptr);
/// Ranks a round's evidence and decides: name the best, call it ambiguous, or stop. The best
/// candidate is named only if `check` (its significance, called for it alone when it would be
/// named or called ambiguous) passes; its notes go into the best result.
Decision rank_and_decide(
    std::vector<CandidateResult> results, const State& S, const Baseline& B, int round,
    const DiagnoseOptions& opt,
    const std::function<Significance(const CandidateResult&)>& check = nullptr);

/// Whether the round's outcome `d` is no discrepancy a user can act on: its best candidate was
/// decisive but does not matter (nothing named yet, it explains opt.explained of the excess and
/// the rest is noise), or nothing was named and what is there is itself below the practical
/// threshold on every record and channel (practically_clean).
bool does_not_matter(const Decision& d, const State& S, const Baseline& B,
                     const std::vector<ExperimentReport>& experiments, const DiagnoseOptions& opt);

/// The verdict after the rounds (fills D.verdict, notes, suggestion; resets S to the baseline
/// when the named effects explain too little).
/// `insignificant`: the last round's best candidate was decisive but did not matter.
void conclude(Diagnosis& D, State& S, const Baseline& B, const std::string& stop_reason,
              bool insignificant, const DiagnoseOptions& opt, const Progress& say);

// ---- augment.cpp -------------------------------------------------------------------------------

/// The state with the best candidate of `d` added (its parameters free from now on).
State add_effect(const State& S, const CandidateResult& c);
/// Augmented predictions and channel fits of every record (D.experiments).
void augment_predictions(Diagnosis& D, const Baseline& B, const State& S,
                         const DiagnoseOptions& opt);

}  // namespace hasel::discrepancy::stages
