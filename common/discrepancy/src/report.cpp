#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "hasel/discrepancy/diagnose.hpp"
#include "hasel/plot/comparison.hpp"

namespace hasel::discrepancy {
namespace {

std::string fmt(const char* f, double x) {
  char b[64];
  std::snprintf(b, sizeof b, f, x);
  return b;
}

std::string safe_name(std::string s) {
  const auto slash = s.find_last_of('/');
  if (slash != std::string::npos) s = s.substr(slash + 1);
  for (char& c : s)
    if (!std::isalnum(static_cast<unsigned char>(c)) && c != '-' && c != '_') c = '_';
  return s;
}

}  // namespace

nlohmann::json report_json(const Diagnosis& d) {
  using nlohmann::json;
  json j;
  j["verdict"] = d.verdict;
  j["effects"] = d.effects;
  j["top_candidates"] = d.top;
  j["suggestion"] = d.suggestion;
  j["notes"] = d.notes;
  j["seconds"] = d.seconds;
  json par = json::array();
  for (const auto& c : catalogue())
    if (d.effect_params.on(c.effect))
      par.push_back(effect_to_json(c.effect, d.effect_params, &d.effect_sigma));
  j["effect_parameters"] = par;
  j["baseline"] = {{"chi2_fit", d.baseline_chi2_fit},
                   {"chi2_holdout", d.baseline_chi2_holdout},
                   {"score", d.baseline_score},
                   {"n_fit", d.n_fit},
                   {"n_holdout", d.n_holdout}};
  json ev = json::array();
  for (const auto& c : d.candidates) {
    json p = json::array();
    for (const auto& v : c.params)
      p.push_back({{"name", v.name}, {"value", v.value}, {"sigma", v.sigma}});
    ev.push_back({{"effect", c.effect},
                  {"round", c.round},
                  {"finalist", c.finalist},
                  {"iterations", c.iterations},
                  {"k", c.k},
                  {"chi2_fit", c.chi2_fit},
                  {"chi2_holdout", c.chi2_holdout},
                  {"aic", c.aic},
                  {"bic", c.bic},
                  {"score", c.score},
                  {"delta_score", c.delta_score},
                  {"explained", c.explained},
                  {"seconds", c.seconds},
                  {"chi2_per_channel",
                   {{"q_fit", c.chi2_q_fit},
                    {"i_fit", c.chi2_i_fit},
                    {"q_holdout", c.chi2_q_holdout},
                    {"i_holdout", c.chi2_i_holdout}}},
                  {"parameters", p}});
    if (c.checked)
      ev.back()["significance"] = {{"practical", c.practical},
                                   {"identifiable", c.identifiable},
                                   {"contribution_q_sigma", c.contribution_q_sigma},
                                   {"contribution_i_sigma", c.contribution_i_sigma},
                                   {"notes", c.notes}};
  }
  j["evidence"] = ev;
  json ex = json::array();
  for (const auto& R : d.experiments) {
    json regs = json::array();
    for (const auto& s : R.regimes)
      regs.push_back({{"regime", s.regime},
                      {"n", s.n},
                      {"rms_q_m", s.rms_q},
                      {"mean_q_m", s.mean_q},
                      {"rms_q_sigma", s.rms_q_sigma},
                      {"rms_i_A", s.rms_i},
                      {"mean_i_A", s.mean_i},
                      {"rms_i_sigma", s.rms_i_sigma}});
    json loads = json::array();
    for (const auto& l : R.load_segments)
      loads.push_back({{"t_begin_s", l.t_begin_s},
                       {"t_end_s", l.t_end_s},
                       {"load_mass_kg", l.mass_kg},
                       {"n", l.n},
                       {"rms_q_m", l.rms_q},
                       {"mean_q_m", l.mean_q},
                       {"rms_q_sigma", l.rms_q_sigma}});
    const auto& T = R.tests;
    ex.push_back(
        {{"source", R.source},
         {"holdout", R.holdout},
         {"sigma_q_m", R.sigma_q},
         {"sigma_i_A", R.sigma_i},
         {"resolution_q_m", R.resolution_q},
         {"resolution_i_A", R.resolution_i},
         {"fit_q_nominal", R.nominal.fit_q},
         {"fit_q_augmented", R.augmented.fit_q},
         {"fit_i_nominal", R.nominal.fit_i},
         {"fit_i_augmented", R.augmented.fit_i},
         {"ceiling_q", R.nominal.ceiling_q},
         {"ceiling_i", R.nominal.ceiling_i},
         {"chi2_red_nominal", (R.nominal.chi2_q + R.nominal.chi2_i) /
                                  std::max<double>(1, R.nominal.n_q + R.nominal.n_i)},
         {"chi2_red_augmented", (R.augmented.chi2_q + R.augmented.chi2_i) /
                                    std::max<double>(1, R.augmented.n_q + R.augmented.n_i)},
         {"consistent_with_noise", R.consistent_with_noise},
         {"noise_failures", R.noise_failures},
         {"native_rate_Hz", R.native_rate_Hz},
         {"fit_rate_Hz", R.fit_rate_Hz},
         {"masked_fraction", R.masked_fraction},
         {"load_segments", loads},
         {"regimes", regs},
         {"tests",
          {{"ljung_box_Q", T.ljung_box_Q},
           {"ljung_box_lags", T.ljung_box_lags},
           {"ljung_box_z", T.ljung_box_z},
           {"corr_V", T.corr_V},
           {"corr_dVdt", T.corr_dVdt},
           {"corr_V_max", T.corr_V_max},
           {"lag_V_s", T.lag_V_s},
           {"corr_dVdt_max", T.corr_dVdt_max},
           {"lag_dVdt_s", T.lag_dVdt_s},
           {"hold_drift_m_per_s", T.hold_drift_m_per_s},
           {"hold_drift_sigma", T.hold_drift_sigma},
           {"hold_drift_z", T.hold_drift_z},
           {"loop_area", T.loop_area},
           {"loop_area_z", T.loop_area_z},
           {"corr_V_z", T.corr_V_z},
           {"corr_dVdt_z", T.corr_dVdt_z},
           {"corr_i_V", T.corr_i_V}}}});
  }
  j["experiments"] = ex;
  return j;
}

std::string report_markdown(const Diagnosis& d) {
  std::ostringstream o;
  o << "# hasel diagnose report\n\n**Verdict: " << d.verdict << "**";
  for (std::size_t k = 0; k < d.effects.size(); ++k)
    o << (k ? " + " : " — ") << "`" << d.effects[k] << "`";
  o << "\n\n";
  if (!d.suggestion.empty()) o << d.suggestion << "\n\n";
  for (const auto& n : d.notes) o << "- " << n << "\n";
  if (!d.effects.empty()) {
    o << "## Identified parameters\n\n| effect | parameter | value | std err "
         "|\n|---|---|---|---|\n";
    for (const auto& c : catalogue())
      if (d.effect_params.on(c.effect))
        for (const auto& p : c.params)
          o << "| " << c.name << " | " << p.name << " | " << fmt("%.5g", d.effect_params[p.id])
            << " | " << fmt("%.3g", d.effect_sigma[p.id]) << " |\n";
    o << "\n";
  }
  o << "## Fit % (100 (1 - ||y - yhat|| / ||y - mean y||))\n\n"
       "| experiment | role | q nominal | q augmented | q ceiling | i nominal | i augmented | i "
       "ceiling |\n"
       "|---|---|---|---|---|---|---|---|\n";
  for (const auto& R : d.experiments)
    o << "| " << R.source << " | " << (R.holdout ? "held out" : "fit") << " | "
      << fmt("%.2f", R.nominal.fit_q) << " | " << fmt("%.2f", R.augmented.fit_q) << " | "
      << fmt("%.2f", R.nominal.ceiling_q) << " | " << fmt("%.2f", R.nominal.fit_i) << " | "
      << fmt("%.2f", R.augmented.fit_i) << " | " << fmt("%.2f", R.nominal.ceiling_i) << " |\n";
  o << "\n## Records as fitted\n\n| experiment | native rate [Hz] | fit rate [Hz] | masked by the "
       "rate check | consistent with noise | tests failed |\n"
       "|---|---|---|---|---|---|\n";
  for (const auto& R : d.experiments) {
    std::string f;
    for (const auto& x : R.noise_failures) f += (f.empty() ? "" : ", ") + x;
    o << "| " << R.source << " | " << fmt("%.0f", R.native_rate_Hz) << " | "
      << fmt("%.1f", R.fit_rate_Hz) << " | " << fmt("%.2f %%", 100 * R.masked_fraction) << " | "
      << (R.consistent_with_noise ? "yes" : "no") << " | " << f << " |\n";
  }
  bool any_loads = false;
  for (const auto& R : d.experiments) any_loads = any_loads || !R.load_segments.empty();
  if (any_loads) {
    o << "\n## Load segments (nominal q residual per constant-load interval)\n\n"
         "| experiment | from [s] | to [s] | load [kg] | n | rms q [um] | mean q [um] | rms / "
         "sigma |\n|---|---|---|---|---|---|---|---|\n";
    for (const auto& R : d.experiments)
      for (const auto& l : R.load_segments)
        o << "| " << R.source << " | " << fmt("%.3f", l.t_begin_s) << " | "
          << fmt("%.3f", l.t_end_s) << " | " << fmt("%.4g", l.mass_kg) << " | " << l.n << " | "
          << fmt("%.3g", l.rms_q * 1e6) << " | " << fmt("%.3g", l.mean_q * 1e6) << " | "
          << fmt("%.3g", l.rms_q_sigma) << " |\n";
  }
  o << "\n## Evidence (score = BIC on the fit data + chi2 on held-out data; gain = baseline - "
       "score)\n\n"
       "baseline score "
    << fmt("%.6g", d.baseline_score) << " (chi2 fit " << fmt("%.6g", d.baseline_chi2_fit)
    << ", held out " << fmt("%.6g", d.baseline_chi2_holdout) << ", n " << d.n_fit << " + "
    << d.n_holdout
    << ")\n\n"
       "Candidates marked * were fitted in the first pass only (best screened start, a few "
       "iterations); the\n"
       "finalists were optimised to convergence from several starts.\n\n"
       "| round | effect | k | chi2 fit | chi2 held out | AIC | BIC | score gain | explained | "
       "parameters |\n"
       "|---|---|---|---|---|---|---|---|---|---|\n";
  for (const auto& c : d.candidates) {
    o << "| " << c.round << " | " << c.effect << (c.finalist ? "" : " *") << " | " << c.k << " | "
      << fmt("%.6g", c.chi2_fit) << " | " << fmt("%.6g", c.chi2_holdout) << " | "
      << fmt("%.6g", c.aic) << " | " << fmt("%.6g", c.bic) << " | " << fmt("%.4g", c.delta_score)
      << " | " << fmt("%.1f %%", 100 * c.explained) << " | ";
    for (const auto& p : c.params)
      o << p.name << " = " << fmt("%.4g", p.value) << " ± " << fmt("%.2g", p.sigma) << "; ";
    o << "|\n";
  }
  for (const auto& c : d.candidates)
    if (c.checked) {
      o << "\nSignificance of `" << c.effect << "` (round " << c.round << "): contribution "
        << fmt("%.3g", c.contribution_q_sigma) << " sigma rms on q, "
        << fmt("%.3g", c.contribution_i_sigma) << " sigma on i; "
        << (c.practical ? "practical" : "below the practical threshold") << ", "
        << (c.identifiable ? "identifiable" : "not identifiable") << "\n";
      for (const auto& n : c.notes) o << "- " << n << "\n";
    }
  o << "\n## Where the nominal residual sits\n\n"
       "| experiment | regime | n | rms q [um] | mean q [um] | rms q / sigma | rms i [uA] | mean i "
       "[uA] |\n"
       "|---|---|---|---|---|---|---|---|\n";
  for (const auto& R : d.experiments)
    for (const auto& s : R.regimes)
      o << "| " << R.source << " | " << s.regime << " | " << s.n << " | "
        << fmt("%.3g", s.rms_q * 1e6) << " | " << fmt("%.3g", s.mean_q * 1e6) << " | "
        << fmt("%.3g", s.rms_q_sigma) << " | " << fmt("%.3g", s.rms_i * 1e6) << " | "
        << fmt("%.3g", s.mean_i * 1e6) << " |\n";
  o << "\n## Residual tests (nominal, q channel)\n\n"
       "| experiment | Ljung-Box Q (20 lags) | z | corr V | corr dV/dt | max corr V (lag s) | max "
       "corr dV/dt (z) | hold drift [um/s] | drift/sigma (z) | loop area (z) | corr(i res, V) |\n"
       "|---|---|---|---|---|---|---|---|---|---|---|\n";
  for (const auto& R : d.experiments) {
    const auto& T = R.tests;
    o << "| " << R.source << " | " << fmt("%.4g", T.ljung_box_Q) << " | "
      << fmt("%.1f", T.ljung_box_z) << " | " << fmt("%.2f", T.corr_V) << " | "
      << fmt("%.2f", T.corr_dVdt) << " | " << fmt("%.2f", T.corr_V_max) << " ("
      << fmt("%.3f", T.lag_V_s) << ") | " << fmt("%.2f", T.corr_dVdt_max) << " ("
      << fmt("%.1f", T.corr_dVdt_z) << ") | " << fmt("%.3g", T.hold_drift_m_per_s * 1e6) << " | "
      << fmt("%.3g", T.hold_drift_sigma) << " (" << fmt("%.1f", T.hold_drift_z) << ") | "
      << fmt("%.3f", T.loop_area) << " (" << fmt("%.1f", T.loop_area_z) << ") | "
      << fmt("%.2f", T.corr_i_V) << " |\n";
  }
  o << "\nFigures: plot_<k>_<experiment>.png / .svg per experiment (measured / nominal / "
       "augmented, "
       "residuals, voltage; the series in .csv, drawn again by `hasel plot <this folder>`).\n";
  return o.str();
}

void write_report(const model::ModelFile& nominal, const Diagnosis& d, const std::string& dir) {
  std::filesystem::create_directories(dir);
  {
    std::ofstream f(dir + "/report.json");
    f << report_json(d).dump(2) << "\n";
  }
  {
    std::ofstream f(dir + "/report.md");
    f << report_markdown(d);
  }
  if (!d.effects.empty())
    model::save_model_file(augmented_model(nominal, d), dir + "/augmented_model.json");
  int k = 0;
  for (const auto& R : d.experiments) {
    plot::ComparisonData c;
    c.title = R.source + (R.holdout ? " (held out)" : " (fitted)");
    c.t = R.t;
    c.v = R.v;
    c.q = R.q;
    c.i = R.i;
    c.q_valid = R.q_valid;
    c.models.push_back({"nominal", R.q_nom, R.i_nom});
    if (!R.q_aug.empty()) c.models.push_back({"augmented", R.q_aug, R.i_aug});
    plot::write_comparison(c, dir + "/plot_" + std::to_string(k++) + "_" + safe_name(R.source));
  }
}

}  // namespace hasel::discrepancy
