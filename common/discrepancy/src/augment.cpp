// Stage "augment": the model the rounds build on, a named effect added to it, the augmented
// predictions of every record and the augmented model file.
#include "hasel/discrepancy/stages.hpp"

namespace hasel::discrepancy {
namespace stages {

State initial_state(const Baseline& B) {
  State S;
  S.fp = B.nominal_fp;
  S.z = B.fit.z;
  S.p = B.params;
  S.e = B.effects;
  S.score = B.score;
  S.chi2 = B.chi2_total;
  S.fit = B.fit.fit;
  S.hold = B.fit.hold;
  return S;
}

State add_effect(const State& S, const CandidateResult& c) {
  State N = S;
  const Effect e = parse_effect(c.effect);
  N.named.push_back(e);
  N.e = c.fitted;
  N.p = c.nominal_params;
  // The new effect's parameters stay free in later rounds.
  for (const auto& f : effect_free_params(e)) N.fp.push_back(f);
  N.z = z_of(N.fp, N.p, N.e);
  N.score = c.score;
  N.chi2 = c.chi2_fit + c.chi2_holdout;
  N.fit.q = c.chi2_q_fit;
  N.fit.i = c.chi2_i_fit;
  N.hold.q = c.chi2_q_holdout;
  N.hold.i = c.chi2_i_holdout;
  N.remainder_ok = true;
  N.remainder_why.clear();
  N.sigma = EffectParams{};
  for (const auto& pv : c.params)
    for (const auto& f : N.fp)
      if (!f.nominal && f.name == pv.name) N.sigma[f.eid] = pv.sigma;
  return N;
}

void augment_predictions(Diagnosis& D, const Baseline& B, const State& S,
                         const DiagnoseOptions& opt) {
  Problem P = B.P;
  P.base_p = S.p;
  P.base_e = S.e;
  P.fp.clear();
  const std::size_t nf = P.fit.size();
  parallel_for(nf + P.hold.size(), opt.num_threads, [&](std::size_t k) {
    const FitRecord& d = k < nf ? P.fit[k] : P.hold[k - nf];
    const auto tr = simulate(P, d, nullptr);
    auto& R = D.experiments[k];
    R.q_aug = tr.q;
    R.i_aug = tr.i;
    R.augmented = channel_fit(d, tr, P.use_current);
  });
}

}  // namespace stages

model::ModelFile augmented_model(const model::ModelFile& nominal, const Diagnosis& d) {
  model::ModelFile m = nominal;
  m.params = d.nominal_params;
  m.effects = nlohmann::json::array();
  for (const auto& c : catalogue())
    if (d.effect_params.on(c.effect))
      m.effects.push_back(effect_to_json(c.effect, d.effect_params, &d.effect_sigma));
  std::string names;
  for (const auto& e : d.effects) names += (names.empty() ? "" : " + ") + e;
  m.description = nominal.description +
                  " | augmented by hasel diagnose: " + (names.empty() ? "no effect" : names);
  return m;
}

}  // namespace hasel::discrepancy
