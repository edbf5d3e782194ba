// Stage "load": the records at their fit rate (fit_rate.hpp), the nominal parameters to refit,
// the candidates and the baseline fit every later decision is measured against.
#include <algorithm>
#include <cstdio>

#include "hasel/discrepancy/stages.hpp"

namespace hasel::discrepancy::stages {
namespace {

using identify::median;

std::vector<FreeP> nominal_free_params(const model::ModelFile& nominal,
                                       const DiagnoseOptions& opt) {
  std::vector<FreeP> out;
  const auto specs = identify::default_specs(nominal.params);
  for (auto id : opt.refit_nominal) {
    FreeP f;
    f.nominal = true;
    f.nid = id;
    f.name = identify::param_name(id);
    const auto& sp = specs[static_cast<std::size_t>(id)];
    f.lo = sp.lower;
    f.hi = sp.upper;
    const double v0 = identify::param_ref(nominal.params, id);
    f.scale = std::abs(v0) > 1e-12 ? std::abs(v0) : sp.typical;
    out.push_back(f);
  }
  return out;
}

/// The quantisation step of a channel: the smallest gap between distinct values when (nearly)
/// every gap is a whole multiple of it (an ADC's lattice); 0 when the values are not on one.
double quantum(const std::vector<double>& x, const std::vector<std::uint8_t>* valid) {
  std::vector<double> u;
  for (std::size_t k = 0; k < x.size(); ++k)
    if ((!valid || (*valid)[k]) && std::isfinite(x[k])) u.push_back(x[k]);
  if (u.size() < 100) return 0.0;
  std::sort(u.begin(), u.end());
  u.erase(std::unique(u.begin(), u.end()), u.end());
  if (u.size() < 3) return 0.0;
  std::vector<double> gaps;
  for (std::size_t k = 1; k < u.size(); ++k) gaps.push_back(u[k] - u[k - 1]);
  std::vector<double> sorted = gaps;
  std::nth_element(sorted.begin(), sorted.begin() + static_cast<long>(sorted.size() / 10),
                   sorted.end());
  const double step = sorted[sorted.size() / 10];
  if (!(step > 0)) return 0.0;
  std::size_t on = 0;
  for (double g : gaps) {
    const double m = g / step;
    on += std::abs(m - std::round(m)) < 1e-3 * std::max(1.0, m) && std::round(m) >= 1;
  }
  return on >= 0.9 * static_cast<double>(gaps.size()) ? step : 0.0;
}

double span(const std::vector<double>& x, const std::vector<std::uint8_t>* valid) {
  double lo = INFINITY, hi = -INFINITY;
  for (std::size_t k = 0; k < x.size(); ++k)
    if ((!valid || (*valid)[k]) && std::isfinite(x[k])) {
      lo = std::min(lo, x[k]);
      hi = std::max(hi, x[k]);
    }
  return hi > lo ? hi - lo : 0.0;
}

}  // namespace

/// Current with an offset taken only where the true current is zero in every catalogue effect:
/// quiet samples at (near) zero voltage. identify's offset also uses DC holds, where leakage
/// carries a real current.
std::vector<double> corrected_current(const identify::PreparedExperiment& e) {
  std::vector<double> i = e.i;
  double vmax = 0;
  for (double x : e.v) vmax = std::max(vmax, std::abs(x));
  std::vector<double> quiet;
  for (std::size_t j = 2; j + 2 < e.size(); ++j)
    if (std::abs(e.v[j]) < 0.03 * vmax && std::abs(e.v[j + 2] - e.v[j - 2]) < 0.01 * vmax)
      quiet.push_back(e.i[j] + e.current_offset_A);
  if (quiet.size() > 20) {
    const double off = median(quiet);
    for (double& x : i) x = x + e.current_offset_A - off;
  }
  return i;
}

Baseline load(const model::ModelFile& nominal, const std::vector<identify::PreparedExperiment>& fit,
              const std::vector<identify::PreparedExperiment>& holdout, const DiagnoseOptions& opt,
              const Progress& say) {
  if (fit.empty()) throw std::invalid_argument("diagnose: no experiment to fit");
  Baseline B;
  Problem& P = B.P;
  P.base_p = nominal.params;
  P.base_e = effects_from_json(nominal.effects);
  P.use_current = opt.use_current;
  P.integ = opt.integrator;
  B.effects = P.base_e;
  // The fit records: each experiment at the rate chosen (and validated) for it.
  {
    std::vector<const identify::PreparedExperiment*> all;
    for (const auto& e : fit) all.push_back(&e);
    for (const auto& e : holdout) all.push_back(&e);
    std::vector<FitRecord> recs(all.size());
    std::vector<std::string> logs(all.size());
    parallel_for(all.size(), opt.num_threads, [&](std::size_t k) {
      const auto& e = *all[k];
      const auto i = corrected_current(e);
      const auto le = opt.load_events.find(e.source);
      // A record whose V is held between samples is fitted at its loaded rate (the decimation's
      // input pre-distortion assumes a V linear between samples).
      const bool hold = opt.input_hold.count(e.source) > 0;
      AugOptions integ = P.integ;
      integ.input_hold = hold;
      FitRateOptions fro = opt.fit_rate;
      if (hold) fro.rate_Hz = -1;
      recs[k] = make_fit_record(
          e, i, identify::noise_sigma(i), P.base_p, P.base_e, integ, P.use_current, fro, &logs[k],
          le == opt.load_events.end() ? std::vector<LoadEvent>{} : le->second);
      recs[k].input_hold = hold;
      // Resolution: the data's quantisation step (which also bounds the noise from below: a
      // quantised record is never more precise than step / sqrt(12) per sample), at least a
      // fraction of the channel's span.
      auto& r = recs[k];
      // Rows the record lacked and that were filled (repair_gaps): not data. A fit sample is
      // masked when its window (q: the block mean around t_k; i: the mean over
      // (t_{k-1}, t_k]) overlaps a filled interval.
      const auto g = opt.filled_gaps.find(e.source);
      if (g != opt.filled_gaps.end()) {
        // One sweep: the samples (ascending t) against the intervals sorted by their start.
        auto gaps = g->second;
        std::sort(gaps.begin(), gaps.end());
        std::size_t first = 0;  // the first interval that can still overlap a later sample
        for (std::size_t j = 0; j < r.size(); ++j) {
          while (first < gaps.size() && gaps[first].second <= r.t[j] - r.dt_s) ++first;
          for (std::size_t m = first; m < gaps.size() && gaps[m].first < r.t[j] + r.dt_s; ++m)
            if (r.t[j] - r.dt_s < gaps[m].second) {
              r.q_valid[j] = 0;
              r.i_valid[j] = 0;
            }
        }
      }
      const double dq = quantum(e.q, &e.q_valid), di = quantum(i, nullptr);
      const double f = std::max(1, r.factor);
      r.sigma_q = std::max(r.sigma_q, dq / std::sqrt(12.0 * f));
      if (di > 0) r.sigma_i = std::max(r.sigma_i, di / std::sqrt(12.0 * f));
      r.resolution_q_m = std::max(dq, opt.min_relative_resolution * span(e.q, &e.q_valid));
      r.resolution_i_A = std::max(di, opt.min_relative_resolution * span(i, nullptr));
    });
    for (std::size_t k = 0; k < all.size(); ++k) {
      say(logs[k]);
      (k < fit.size() ? P.fit : P.hold).push_back(std::move(recs[k]));
    }
  }
  B.candidates = opt.candidates;
  if (B.candidates.empty())
    for (const auto& c : catalogue()) B.candidates.push_back(c.effect);
  B.nominal_fp = nominal_free_params(nominal, opt);

  // Baseline (nominal, possibly refitted).
  say("baseline: simulating the nominal model on " + std::to_string(fit.size()) + " fit + " +
      std::to_string(holdout.size()) + " held-out experiments");
  P.fp = B.nominal_fp;
  B.fit = run_fit(P, {z_of(P.fp, P.base_p, P.base_e)}, opt);
  {
    model::ModelParams p;
    EffectParams e;
    apply(P, B.fit.z.data(), p, e);
    P.base_p = p;
  }
  B.params = P.base_p;
  B.input_floor_fit = input_sampling_floor(P, P.fit, B.fit.z.data());
  B.input_floor_hold = input_sampling_floor(P, P.hold, B.fit.z.data());
  const auto& base = B.fit;
  B.lnn = std::log(std::max<double>(2.0, static_cast<double>(base.fit.n())));
  B.score = base.fit.total() + static_cast<double>(B.nominal_fp.size()) * B.lnn + base.hold.total();
  B.chi2_total = base.fit.total() + base.hold.total();
  B.n_total = static_cast<double>(base.fit.n() + base.hold.n());
  // The excess chi-square a candidate must explain is never taken below its own noise
  // fluctuation sqrt(2 n): below that there is nothing to explain, and a decisive but small
  // gain (an effect fitting a sampling artefact, e.g. mass_scale 0.9999 on an effect-free
  // staircase at 250 Hz: chi2 -19 of 6500) must not count as explaining all of it.
  B.excess_floor = std::sqrt(2.0 * std::max(1.0, B.n_total));
  {
    char b[200];
    std::snprintf(b, sizeof b, "baseline chi2/n: fit %.4g (n %zu), held-out %.4g (n %zu)",
                  base.fit.total() / std::max<std::size_t>(1, base.fit.n()), base.fit.n(),
                  base.hold.n() ? base.hold.total() / base.hold.n() : 0.0, base.hold.n());
    say(b);
    const auto &ff = B.input_floor_fit, &fh = B.input_floor_hold;
    auto red = [](double c, std::size_t n) { return n ? c / static_cast<double>(n) : 0.0; };
    std::snprintf(b, sizeof b,
                  "input sampling alone, chi2/n: fit q %.3g i %.3g, held-out q %.3g i %.3g",
                  red(ff.q, ff.nq), red(ff.i, ff.ni), red(fh.q, fh.nq), red(fh.i, fh.ni));
    say(b);
  }
  return B;
}

}  // namespace hasel::discrepancy::stages
