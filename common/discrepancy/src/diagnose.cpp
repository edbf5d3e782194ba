// diagnose(): the composition of the stages (stages.hpp):
// load -> locate -> rounds of (screen -> fit -> rank and decide -> augment) -> conclude ->
// augmented predictions. report.cpp writes what it returns.
#include "hasel/discrepancy/diagnose.hpp"

#include <cstdio>

#include "hasel/discrepancy/stages.hpp"

namespace hasel::discrepancy {

Diagnosis diagnose(const model::ModelFile& nominal,
                   const std::vector<identify::PreparedExperiment>& fit,
                   const std::vector<identify::PreparedExperiment>& holdout,
                   const DiagnoseOptions& opt) {
  using namespace stages;
  const Progress say(opt.progress);
  const Baseline B = load(nominal, fit, holdout, opt, say);
  Diagnosis D;
  D.notes = opt.data_notes;
  D.n_fit = B.fit.fit.n();
  D.n_holdout = B.fit.hold.n();
  D.baseline_chi2_fit = B.fit.fit.total();
  D.baseline_chi2_holdout = B.fit.hold.total();
  D.baseline_score = B.score;

  Location L = locate(B, opt, say);
  D.experiments = std::move(L.experiments);
  bool consistent = L.consistent;
  if (consistent) {
    D.verdict = "no_discrepancy";
    say("residuals are consistent with the noise: no discrepancy");
  }

  State S = initial_state(B);
  std::string stop_reason;
  bool insignificant = false;
  for (int round = 1; round <= opt.max_rounds && !consistent; ++round) {
    auto jobs = candidate_jobs(B.P, S, B.candidates);
    if (jobs.empty()) break;
    say("round " + std::to_string(round) + ": " + std::to_string(jobs.size()) +
        " candidates, first pass (best start, " + std::to_string(opt.screen_iterations) +
        " iterations)");
    auto report = [&](const Job& j, const char* pass) {
      const auto cr = evidence(j, round, S, B);
      char b[400];
      std::snprintf(b, sizeof b,
                    "  %-24s %s: chi2 fit %.6g, held-out %.6g, score gain %.4g, explains %.1f %% "
                    "(%d iterations, %.1f s)",
                    cr.effect.c_str(), pass, cr.chi2_fit, cr.chi2_holdout, cr.delta_score,
                    100 * cr.explained, j.iterations, j.seconds);
      say(b);
    };
    Round R = screen(round, std::move(jobs), B.lnn, opt, report);
    {
      std::string names;
      for (std::size_t r = 0; r < R.finalists.size(); ++r)
        names += (r ? ", " : "") + effect_name(R.jobs[R.finalists[r]].effect);
      say("round " + std::to_string(round) + ": finalists " + names);
    }
    fit_finalists(R, opt, report);
    std::vector<CandidateResult> results;
    for (const auto& j : R.jobs) results.push_back(evidence(j, round, S, B));
    auto check = [&](const CandidateResult& c) {
      for (const auto& j : R.jobs)
        if (effect_name(j.effect) == c.effect) return significance(j, opt);
      return Significance{};
    };
    const Decision d = rank_and_decide(std::move(results), S, B, round, opt, check);
    insignificant = does_not_matter(d, S, B, D.experiments, opt);
    for (const auto& n : d.results[0].notes) say("  " + n);
    for (const auto& r : d.results) D.candidates.push_back(r);
    if (d.action == Decision::kName) {
      const auto& c1 = d.results[0];
      S = add_effect(S, c1);
      S.remainder_ok = remainder_consistent(S.fit, S.hold, opt, &S.remainder_why, B.input_floor_fit,
                                            B.input_floor_hold);
      if (!S.remainder_ok) say("  what is left is not noise: " + S.remainder_why);
      say("  -> " + c1.effect + " (score gain " + std::to_string(c1.delta_score) + ", margin " +
          (d.results.size() > 1 ? std::to_string(d.results[1].score - c1.score)
                                : std::string("-")) +
          ")");
      consistent = noise_consistent(S.chi2, B.fit.fit.n() + B.fit.hold.n(), opt);
      if (d.total_explained >= opt.explained && consistent && S.remainder_ok) break;
      continue;
    }
    if (d.action == Decision::kAmbiguous) {
      D.verdict = "ambiguous";
      D.top = {d.results[0].effect, d.results[1].effect};
      D.suggestion = discriminating_experiment(parse_effect(d.results[0].effect),
                                               parse_effect(d.results[1].effect));
    }
    stop_reason = d.stop_reason;
    break;
  }
  conclude(D, S, B, stop_reason, insignificant, opt, say);
  augment_predictions(D, B, S, opt);
  D.seconds = say.seconds();
  say("verdict: " + D.verdict +
      (D.effects.empty()
           ? ""
           : " (" + D.effects.front() + (D.effects.size() > 1 ? " + " + D.effects[1] : "") + ")"));
  return D;
}

}  // namespace hasel::discrepancy
