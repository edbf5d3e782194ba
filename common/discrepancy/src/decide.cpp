// Stage "rank and decide": the evidence of every candidate of a round (chi-square, AIC, BIC,
// held-out chi-square, score, share of the excess explained), the round's decision (name the
// best, ambiguous, or stop) and the verdict after the rounds.
#include <algorithm>
#include <cstdio>

#include "hasel/discrepancy/stages.hpp"

namespace hasel::discrepancy::stages {

CandidateResult evidence(const Job& j, int round, const State& S, const Baseline& B) {
  CandidateResult cr;
  cr.effect = effect_info(j.effect).name;
  cr.round = round;
  cr.k = static_cast<int>(j.Q.fp.size());
  cr.chi2_fit = j.fo.fit.total();
  cr.chi2_holdout = j.fo.hold.total();
  cr.aic = cr.chi2_fit + 2.0 * cr.k;
  cr.bic = cr.chi2_fit + cr.k * B.lnn;
  cr.score = cr.bic + cr.chi2_holdout;
  cr.delta_score = S.score - cr.score;
  cr.chi2_q_fit = j.fo.fit.q;
  cr.chi2_i_fit = j.fo.fit.i;
  cr.chi2_q_holdout = j.fo.hold.q;
  cr.chi2_i_holdout = j.fo.hold.i;
  cr.explained =
      explained_fraction(excess_of(S.fit, S.hold), excess_of(j.fo.fit, j.fo.hold), B.excess_floor);
  model::ModelParams p;
  apply(j.Q, j.fo.z.data(), p, cr.fitted);
  cr.nominal_params = p;
  for (std::size_t k = 0; k < j.Q.fp.size(); ++k)
    cr.params.push_back({j.Q.fp[k].name, j.fo.z[k] * j.Q.fp[k].scale, j.fo.sigma[k], 0});
  cr.seconds = j.seconds;
  cr.finalist = j.finalist;
  cr.iterations = j.iterations;
  return cr;
}

int channel_vote(const CandidateResult& a, const CandidateResult& b, const State& S,
                 const DiagnoseOptions& opt, std::string* why) {
  struct Ch {
    const char* name;
    double before, after_a, after_b, n;
  };
  const double nq = static_cast<double>(S.fit.nq + S.hold.nq),
               ni = static_cast<double>(S.fit.ni + S.hold.ni);
  const Ch ch[2] = {{"q", S.fit.q + S.hold.q - nq, a.chi2_q_fit + a.chi2_q_holdout - nq,
                     b.chi2_q_fit + b.chi2_q_holdout - nq, nq},
                    {"i", S.fit.i + S.hold.i - ni, a.chi2_i_fit + a.chi2_i_holdout - ni,
                     b.chi2_i_fit + b.chi2_i_holdout - ni, ni}};
  // A channel where both explain at least vote_share of the excess: their signatures coincide
  // there. A channel that decides: a decisive, material difference where the loser's signature
  // is absent (it explains less than vote_share, or adds an excess that is not there).
  int coincide = -1, prefers_a = -1, prefers_b = -1;
  double share_a[2] = {0, 0}, share_b[2] = {0, 0};
  for (int c = 0; c < 2; ++c) {
    if (ch[c].n <= 0) continue;
    // Gains measured against what the channel carries (never less than its noise fluctuation).
    const double scale = std::max(std::max(0.0, ch[c].before), std::sqrt(2.0 * ch[c].n));
    const double ga = std::max(0.0, ch[c].before) - std::max(0.0, ch[c].after_a);
    const double gb = std::max(0.0, ch[c].before) - std::max(0.0, ch[c].after_b);
    share_a[c] = ga / scale;
    share_b[c] = gb / scale;
    // A difference decides when it is decisive in chi-square and a material share of the channel;
    // a candidate that adds an excess where there is none loses the channel too (gain < 0).
    const double diff = ga - gb;
    const bool material = std::abs(diff) > std::max(opt.margin, opt.vote_share * scale);
    const bool both = share_a[c] >= opt.vote_share && share_b[c] >= opt.vote_share;
    if (both)
      coincide = c;
    else if (material && diff > 0)
      prefers_a = c;
    else if (material && diff < 0)
      prefers_b = c;
  }
  if (coincide < 0 || (prefers_a >= 0 && prefers_b >= 0) || (prefers_a < 0 && prefers_b < 0))
    return 0;
  const int c = prefers_a >= 0 ? prefers_a : prefers_b;
  if (why) {
    char buf[400];
    std::snprintf(buf, sizeof buf,
                  "every channel votes: %s and %s both explain %s (%.0f %% and %.0f %% of its "
                  "excess); %s decides for %s "
                  "(%.0f %% against %.0f %%)",
                  a.effect.c_str(), b.effect.c_str(), ch[coincide].name, 100 * share_a[coincide],
                  100 * share_b[coincide], ch[c].name,
                  prefers_a >= 0 ? a.effect.c_str() : b.effect.c_str(),
                  100 * (prefers_a >= 0 ? share_a[c] : share_b[c]),
                  100 * (prefers_a >= 0 ? share_b[c] : share_a[c]));
    *why = buf;
  }
  return prefers_a >= 0 ? +1 : -1;
}

Decision rank_and_decide(std::vector<CandidateResult> results, const State& S, const Baseline& B,
                         int round, const DiagnoseOptions& opt,
                         const std::function<Significance(const CandidateResult&)>& check) {
  Decision d;
  std::sort(results.begin(), results.end(), [](const auto& a, const auto& b) {
    if (a.finalist != b.finalist) return a.finalist;
    return a.score < b.score;
  });
  d.results = std::move(results);
  if (d.results.empty()) return d;
  // Every channel votes: of two finalists that explain the same channel, the one the other
  // channel prefers (decisively) ranks first, whatever the joint score says; that channel's
  // verdict is also the margin between them.
  bool vote_margin = false;
  if (opt.channel_vote)
    for (std::size_t k = 1; k < d.results.size() && d.results[k].finalist; ++k) {
      std::string why;
      const int v = channel_vote(d.results[0], d.results[k], S, opt, &why);
      if (v < 0) {
        std::swap(d.results[0], d.results[k]);
        std::swap(d.results[1], d.results[k]);  // the outvoted one is the runner-up
        d.vote = why;
        vote_margin = true;
      } else if (v > 0 && k == 1) {
        d.vote = why;
        vote_margin = true;
      }
    }
  auto& c1 = d.results[0];
  if (!d.vote.empty()) c1.notes.push_back(d.vote);
  d.decisive = c1.delta_score > opt.decisive;
  // Clear margin: the runner-up is worse by the absolute margin and by 10 % of what the best
  // candidate still leaves unexplained (its excess chi-square over the noise), or the channel
  // vote separated them.
  const double c1_excess = std::max(0.0, c1.chi2_fit + c1.chi2_holdout - B.n_total);
  d.margin_ok = d.results.size() < 2 || vote_margin ||
                d.results[1].score - c1.score > std::max(opt.margin, 0.1 * c1_excess);
  Chi2 f1{c1.chi2_q_fit, c1.chi2_i_fit, B.fit.fit.nq, B.fit.fit.ni};
  Chi2 h1{c1.chi2_q_holdout, c1.chi2_i_holdout, B.fit.hold.nq, B.fit.hold.ni};
  d.total_explained =
      explained_fraction(excess_of(B.fit.fit, B.fit.hold), excess_of(f1, h1), B.excess_floor);
  const bool can_continue = round < opt.max_rounds;
  const bool would_name = d.decisive && d.margin_ok &&
                          (c1.explained >= opt.explained || (can_continue && c1.explained >= 0.3));
  const bool would_tie =
      d.decisive && !d.margin_ok && c1.explained >= opt.explained && S.named.empty();
  if ((would_name || would_tie) && check) {
    const Significance sg = check(c1);
    c1.checked = true;
    c1.practical = sg.practical;
    c1.identifiable = sg.identifiable;
    c1.contribution_q_sigma = sg.contribution_q_sigma;
    c1.contribution_i_sigma = sg.contribution_i_sigma;
    c1.notes.insert(c1.notes.end(), sg.notes.begin(), sg.notes.end());
    if (!sg.ok()) {
      d.insignificant = !sg.practical;
      d.unidentifiable = !sg.identifiable;
      d.stop_reason =
          !sg.practical
              ? "the best candidate (" + c1.effect + ") does not matter: " + sg.notes.front()
              : "the best candidate (" + c1.effect + ") is not determined: " + sg.notes.front();
      return d;
    }
  }
  if (would_name) {
    d.action = Decision::kName;
    return d;
  }
  if (would_tie) d.action = Decision::kAmbiguous;
  d.stop_reason = d.decisive
                      ? (d.margin_ok ? "best candidate explains too little" : "no clear margin")
                      : "no candidate gives decisive evidence";
  return d;
}

bool does_not_matter(const Decision& d, const State& S, const Baseline& B,
                     const std::vector<ExperimentReport>& experiments, const DiagnoseOptions& opt) {
  if (d.insignificant) {
    // Decisive but it explains what is there (opt.explained of the excess, the rest noise), or
    // what is there is below the practical threshold.
    const auto& c = d.results[0];
    const Chi2 f{c.chi2_q_fit, c.chi2_i_fit, B.fit.fit.nq, B.fit.fit.ni};
    const Chi2 h{c.chi2_q_holdout, c.chi2_i_holdout, B.fit.hold.nq, B.fit.hold.ni};
    return (S.named.empty() && c.explained >= opt.explained &&
            remainder_consistent(f, h, opt, nullptr, B.input_floor_fit, B.input_floor_hold)) ||
           practically_clean(experiments, opt);
  }
  // Nothing named and nothing explains enough, but what is there is itself below the practical
  // threshold on every record and channel: not a discrepancy a user can act on.
  return d.action == Decision::kStop && S.named.empty() && practically_clean(experiments, opt);
}

void conclude(Diagnosis& D, State& S, const Baseline& B, const std::string& stop_reason,
              bool insignificant, const DiagnoseOptions& opt, const Progress& say) {
  const double final_explained = explained_fraction(excess_of(B.fit.fit, B.fit.hold),
                                                    excess_of(S.fit, S.hold), B.excess_floor);
  const std::size_t n = B.fit.fit.n() + B.fit.hold.n();
  // Structure below the noise: some residual test flagged the records, but the residuals
  // carry no excess over the noise (the chi-square test passes on all data) and no candidate
  // explains a material part of it (none was named). Sampling the input (the model
  // interpolates the measured V between samples; the true V kinks between them) leaves such
  // structure in effect-free records at a few per cent of the noise variance; it is not a
  // discrepancy the data can attribute.
  // Every channel on its own (a channel fitted below its noise must not hide another's excess).
  const bool channels_consistent =
      noise_consistent(B.fit.fit.q + B.fit.hold.q, B.fit.fit.nq + B.fit.hold.nq, opt) &&
      noise_consistent(B.fit.fit.i + B.fit.hold.i, B.fit.fit.ni + B.fit.hold.ni, opt);
  const bool below_noise =
      S.named.empty() && noise_consistent(B.chi2_total, n, opt) && channels_consistent;
  // Below practical significance (`insignificant`, decided by the caller): the best candidate
  // does not matter, and it explains what is there or what is there is itself below the
  // practical threshold.
  const bool below_practical = S.named.empty() && insignificant;
  if (D.verdict.empty() && !below_noise && below_practical) {
    D.verdict = "no_discrepancy";
    D.notes.push_back("below the practical threshold: " + stop_reason);
    say("the best candidate does not matter: no discrepancy");
  }
  if (D.verdict.empty() && below_noise) {
    D.verdict = "no_discrepancy";
    std::string flagged;
    for (const auto& R : D.experiments)
      for (const auto& f : R.noise_failures)
        flagged += (flagged.empty() ? "" : ", ") + R.source + ":" + f;
    char b[200];
    std::snprintf(b, sizeof b,
                  "chi2/n %.4g over all %zu samples is consistent with the noise and no candidate "
                  "explains a material part of it",
                  B.chi2_total / std::max(1.0, B.n_total), n);
    D.notes.push_back(std::string("residual structure below the noise level: ") + b +
                      " (tests flagged: " + flagged + ")");
    say("residual structure below the noise level (chi2 consistent, no candidate named): no "
        "discrepancy");
  }
  if (D.verdict.empty()) {
    if (!S.named.empty() && final_explained >= opt.explained && S.remainder_ok) {
      D.verdict = "named";
    } else {
      D.verdict = "unexplained";
      if (!S.named.empty()) {
        if (!S.remainder_ok)
          D.notes.push_back("what is left once named is not noise (" + S.remainder_why +
                            "): a further effect");
        D.notes.push_back("partially explained (" + std::to_string(100 * final_explained) +
                          " % of the excess chi2) by:");
        for (auto e : S.named) D.notes.push_back("  " + effect_name(e));
        S.named.clear();
        S.e = B.effects;
        S.p = B.params;
        S.sigma = EffectParams{};
      }
      // Where it sits: the worst regime of the worst experiment.
      double worst = 0;
      std::string where;
      for (const auto& R : D.experiments)
        for (const auto& s : R.regimes)
          if (s.rms_q_sigma > worst) {
            worst = s.rms_q_sigma;
            where = R.source + ", regime " + s.regime;
          }
      D.suggestion = "largest q residual: " + where + " (" + std::to_string(worst) + " sigma rms)" +
                     (stop_reason.empty() ? "" : "; " + stop_reason);
    }
  }
  for (auto e : S.named) D.effects.push_back(effect_name(e));
  D.effect_params = S.e;
  D.nominal_params = S.p;
  D.effect_sigma = S.sigma;
}

}  // namespace hasel::discrepancy::stages
