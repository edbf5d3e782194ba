#include "suite.hpp"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <functional>
#include <map>
#include <string>
#include <vector>

#include "hasel/discrepancy/diagnose.hpp"
#include "hasel/identify/synthetic.hpp"

namespace hasel::discrepancy::bench {
namespace {

using E = EffectParamId;

struct Case {
  std::string truth;  ///< effect name, "none" or "invented"
  std::string label;
  EffectParams effects;
  std::function<void(io::Experiment&)> tamper;  ///< out-of-catalogue effect on the record
  int fit_profile = 3, hold_profile = 5;
  double mass = 0.2, rate = 250, volts = 5000, q_noise = 1e-6, i_noise = 2e-6;
  double fit_s = 8, hold_s = 5;
  unsigned seed = 100;
};

/// Two sizes of every effect: {small, large} parameter sets.
std::map<Effect, std::vector<std::vector<std::pair<EffectParamId, double>>>> sizes(double i_peak) {
  return {
      {Effect::kLoadMassError, {{{E::kMassScale, 0.85}}, {{E::kMassScale, 1.4}}}},
      {Effect::kSensorDelay, {{{E::kDelay, 0.0025}}, {{E::kDelay, 0.008}}}},
      {Effect::kLeakage, {{{E::kLeakG, 2e-9}}, {{E::kLeakG, 1e-8}}}},
      {Effect::kChargeRetention,
       {{{E::kRetKappa, 0.1}, {E::kRetTau, 0.4}}, {{E::kRetKappa, 0.6}, {E::kRetTau, 3.0}}}},
      {Effect::kZippingThreshold, {{{E::kVOn, 600.0}}, {{E::kVOn, 2000.0}}}},
      {Effect::kViscoelasticCreep,
       {{{E::kCreepK, 80.0}, {E::kCreepTau, 0.5}}, {{E::kCreepK, 500.0}, {E::kCreepTau, 2.5}}}},
      {Effect::kCoulombFriction, {{{E::kCoulombF, 0.04}}, {{E::kCoulombF, 0.25}}}},
      {Effect::kAmplifierCurrentLimit, {{{E::kIMax, 0.6 * i_peak}}, {{E::kIMax, 0.3 * i_peak}}}},
      {Effect::kHysteresis,
       {{{E::kHystF, 0.03}, {E::kHystX, 5e-5}}, {{E::kHystF, 0.15}, {E::kHystX, 2e-4}}}},
      {Effect::kSensorBaselineDrift,
       {{{E::kDriftRate, 1e-6}}, {{E::kDriftRate, 3e-6}, {E::kDriftCurv, -1.5e-7}}}},
      {Effect::kCurrentOffset, {{{E::kCurrentOffset, 4e-6}}, {{E::kCurrentOffset, -8e-6}}}},
      {Effect::kDielectricAbsorption,
       {{{E::kAbsKappa1, 20.0}, {E::kAbsTau1, 0.3}, {E::kAbsKappa2, 100.0}, {E::kAbsTau2, 5.0}},
        {{E::kAbsKappa1, 40.0}, {E::kAbsTau1, 0.15}, {E::kAbsKappa2, 200.0}, {E::kAbsTau2, 10.0}}}},
  };
}

std::vector<Case> make_cases(bool quick) {
  const auto truth = identify::synthetic_truth();
  // Peak nominal current of the staircase (sizes the current limit).
  double i_peak = 0;
  {
    const auto r = synthetic_record(truth, {}, 0.2, 3, 8, 250, 5000, 0, 0, 1);
    for (double x : r.column("i_A")) i_peak = std::max(i_peak, std::abs(x));
  }
  std::vector<Case> cs;
  unsigned seed = 200;
  const auto table = sizes(i_peak);
  for (const auto& info : catalogue()) {
    const auto it = table.find(info.effect);
    if (it == table.end()) {
      std::printf("suite: no sizes for %s (skipped)\n", info.name.c_str());
      continue;
    }
    for (std::size_t s = 0; s < it->second.size(); ++s) {
      if (quick && s == 0) continue;
      Case c;
      c.truth = info.name;
      c.label = info.name + (s == 0 ? " small" : " large");
      c.effects.enable(info.effect);
      for (auto [id, v] : it->second[s]) c.effects[id] = v;
      // Alternate the forms: records, masses, noise, rates.
      if (s == 0) {
        c.fit_profile = 3;
        c.hold_profile = 5;
        c.mass = 0.12;
        c.rate = 250;
        c.volts = 4500;
        c.q_noise = 1.5e-6;
        c.i_noise = 1.5e-6;
      } else {
        c.fit_profile = 6;
        c.hold_profile = 4;
        c.mass = 0.35;
        c.rate = 400;
        c.volts = 6000;
        c.q_noise = 0.7e-6;
        c.i_noise = 2.5e-6;
      }
      c.seed = seed++;
      cs.push_back(c);
    }
  }
  const int n_none = quick ? 2 : 4;
  for (int k = 0; k < n_none; ++k) {
    Case c;
    c.truth = "none";
    c.label = "none " + std::to_string(k + 1);
    c.fit_profile = k % 2 ? 6 : 3;
    c.hold_profile = k % 2 ? 5 : 4;
    c.mass = 0.1 + 0.1 * k;
    c.rate = k % 2 ? 400 : 250;
    c.volts = 4000 + 700 * k;
    c.q_noise = (0.6 + 0.5 * k) * 1e-6;
    c.i_noise = (1.0 + 0.6 * k) * 1e-6;
    c.seed = seed++;
    cs.push_back(c);
  }
  {
    Case c;
    c.truth = "invented";
    c.label = "invented: 1.7 Hz, 8 um table vibration on q";
    c.tamper = [](io::Experiment& e) {
      auto& q = e.column("q_m");
      const auto& t = e.column("t_s");
      for (std::size_t k = 0; k < q.size(); ++k)
        q[k] += 8e-6 * std::sin(2 * M_PI * 1.7 * t[k] + 0.3);
    };
    c.fit_profile = 6;
    c.seed = seed++;
    cs.push_back(c);
  }
  if (!quick) {
    Case c;
    c.truth = "invented";
    c.label = "invented: laser baseline creeping 15 um over the record";
    c.tamper = [](io::Experiment& e) {
      auto& q = e.column("q_m");
      const auto& t = e.column("t_s");
      const double T = t.back();
      for (std::size_t k = 0; k < q.size(); ++k) q[k] += 15e-6 * (t[k] / T) * (t[k] / T);
    };
    c.fit_profile = 3;
    c.seed = seed++;
    cs.push_back(c);
  }
  return cs;
}

}  // namespace

int run_suite(bool quick, int threads, const std::string& only, bool verbose) {
  using Clock = std::chrono::steady_clock;
  const auto t0 = Clock::now();
  const auto truth = identify::synthetic_truth();
  auto cases = make_cases(quick);
  if (!only.empty())
    cases.erase(
        std::remove_if(cases.begin(), cases.end(),
                       [&](const Case& c) { return c.label.find(only) == std::string::npos; }),
        cases.end());
  std::printf("suite: %zu cases (%s)\n", cases.size(), quick ? "quick" : "full");
  std::map<std::string, std::map<std::string, int>> confusion;
  int effect_cases = 0, correct = 0, namings = 0, false_namings = 0, clean_cases = 0,
      clean_named = 0;
  std::vector<std::string> columns;
  for (const auto& c : cases) {
    auto a = synthetic_record(truth, c.effects, c.mass, c.fit_profile, c.fit_s, c.rate, c.volts,
                              c.q_noise, c.i_noise, c.seed);
    auto b = synthetic_record(truth, c.effects, c.mass, c.hold_profile, c.hold_s, c.rate, c.volts,
                              c.q_noise, c.i_noise, c.seed + 1000);
    if (c.tamper) {
      c.tamper(a);
      c.tamper(b);
    }
    identify::PrepareOptions po;
    po.target_rate_Hz = 0;
    std::vector<identify::PreparedExperiment> fit{identify::prepare_experiment(a, po)},
        hold{identify::prepare_experiment(b, po)};
    model::ModelFile mf;
    mf.params = truth;
    DiagnoseOptions o;
    o.num_threads = threads;
    if (verbose) o.progress = [](const std::string& m) { std::printf("    %s\n", m.c_str()); };
    const auto tc = Clock::now();
    const auto d = diagnose(mf, fit, hold, o);
    const double secs = std::chrono::duration<double>(Clock::now() - tc).count();
    std::string outcome = d.verdict;
    if (d.verdict == "named") {
      outcome = "named " + d.effects[0];
      for (std::size_t k = 1; k < d.effects.size(); ++k) outcome += "+" + d.effects[k];
    }
    const bool is_effect = c.truth != "none" && c.truth != "invented";
    bool ok = false;
    if (is_effect) {
      ++effect_cases;
      ok = d.verdict == "named" && d.effects.size() == 1 && d.effects[0] == c.truth;
      correct += ok;
    } else {
      ++clean_cases;
      ok = c.truth == "none" ? d.verdict == "no_discrepancy"
                             : d.verdict != "named" && d.verdict != "no_discrepancy";
      clean_named += d.verdict == "named";
    }
    if (d.verdict == "named") {
      ++namings;
      const bool right = is_effect && d.effects.size() == 1 && d.effects[0] == c.truth;
      false_namings += !right;
    }
    const std::string col = d.verdict == "named" ? d.effects[0] : d.verdict;
    confusion[c.truth][col]++;
    if (std::find(columns.begin(), columns.end(), col) == columns.end()) columns.push_back(col);
    std::string par;
    if (d.verdict == "named")
      for (const auto& info : catalogue())
        if (d.effect_params.on(info.effect))
          for (const auto& p : info.params) {
            char b2[96];
            std::snprintf(b2, sizeof b2, " %s=%.4g", p.name.c_str(), d.effect_params[p.id]);
            par += b2;
          }
    std::string truthp;
    for (const auto& info : catalogue())
      if (c.effects.on(info.effect))
        for (const auto& p : info.params) {
          char b2[96];
          std::snprintf(b2, sizeof b2, " %s=%.4g", p.name.c_str(), c.effects[p.id]);
          truthp += b2;
        }
    double hq0 = 0, hq1 = 0, ceil = 0;
    for (const auto& R : d.experiments)
      if (R.holdout) {
        hq0 = R.nominal.fit_q;
        hq1 = R.augmented.fit_q;
        ceil = R.nominal.ceiling_q;
      }
    std::printf(
        "%-4s %-52s -> %-34s %6.1f s  held-out q %.2f -> %.2f (ceiling %.2f)  truth:%s  found:%s\n",
        ok ? "ok" : "MISS", c.label.c_str(), outcome.c_str(), secs, hq0, hq1, ceil, truthp.c_str(),
        par.c_str());
    std::fflush(stdout);
  }
  std::printf("\nnaming accuracy: %d / %d effect cases named correctly (%.1f %%)\n", correct,
              effect_cases, effect_cases ? 100.0 * correct / effect_cases : 0.0);
  std::printf(
      "false-discovery rate: %d of %d namings wrong (%.1f %%); records without a catalogue effect "
      "named: %d / %d\n",
      false_namings, namings, namings ? 100.0 * false_namings / namings : 0.0, clean_named,
      clean_cases);
  std::printf("\nconfusion (rows: truth; columns: outcome, named effect or verdict)\n%-26s", "");
  std::sort(columns.begin(), columns.end());
  for (const auto& col : columns) std::printf(" %s", col.c_str());
  std::printf("\n");
  std::vector<std::string> rows;
  for (const auto& info : catalogue()) rows.push_back(info.name);
  rows.push_back("none");
  rows.push_back("invented");
  for (const auto& r : rows) {
    if (!confusion.count(r)) continue;
    std::printf("%-26s", r.c_str());
    for (const auto& col : columns) {
      const int n = confusion[r].count(col) ? confusion[r][col] : 0;
      std::printf(" %*s", static_cast<int>(col.size()), n ? std::to_string(n).c_str() : ".");
    }
    std::printf("\n");
  }
  std::printf("\nsuite wall time %.0f s\n",
              std::chrono::duration<double>(Clock::now() - t0).count());
  return 0;
}

}  // namespace hasel::discrepancy::bench
