// Stage "locate": the baseline residuals of every record put into regimes and bands, their
// statistics, the residual tests and which noise-consistency tests fail.
#include <cstdio>

#include "hasel/discrepancy/stages.hpp"

namespace hasel::discrepancy::stages {
namespace {

constexpr int kNumRegimes = 6;
const char* regime_name(int r) {
  static const char* k[kNumRegimes] = {"rest",    "rising",     "falling",
                                       "holding", "zero_after", "load_change"};
  return k[r];
}

/// Statistics of the nominal q residual over each constant-load interval.
std::vector<LoadSegment> load_segments(const FitRecord& e, const std::vector<LoadEvent>& loads,
                                       const std::vector<double>& rq) {
  std::vector<LoadSegment> out;
  std::vector<double> edges{e.t.front()};
  std::vector<double> masses{e.mass_kg};
  for (const auto& l : loads) {
    edges.push_back(l.t_s);
    masses.push_back(l.mass_kg);
  }
  edges.push_back(e.t.back() + e.dt_s);
  for (std::size_t s = 0; s + 1 < edges.size(); ++s) {
    LoadSegment seg;
    seg.t_begin_s = edges[s];
    seg.t_end_s = edges[s + 1];
    seg.mass_kg = masses[s];
    double s2 = 0, m1 = 0;
    for (std::size_t j = 0; j < e.size(); ++j)
      if (e.q_valid[j] && e.t[j] >= seg.t_begin_s && e.t[j] < seg.t_end_s) {
        ++seg.n;
        s2 += rq[j] * rq[j];
        m1 += rq[j];
      }
    if (seg.n > 0) {
      seg.rms_q = std::sqrt(s2 / seg.n);
      seg.mean_q = m1 / seg.n;
      seg.rms_q_sigma = seg.rms_q / e.sigma_q;
    }
    out.push_back(seg);
  }
  return out;
}

}  // namespace

ChannelFit channel_fit(const FitRecord& e, const AugTrajectory<double>& tr, bool use_current) {
  ChannelFit f;
  f.fit_q = identify::fit_percent(e.q, tr.q, &e.q_valid);
  f.fit_i = identify::fit_percent(e.i, tr.i, &e.i_valid);
  auto ceiling = [](const std::vector<double>& y, double s, const std::vector<std::uint8_t>* m) {
    double mean = 0, n = 0;
    for (std::size_t j = 0; j < y.size(); ++j)
      if (!m || (*m)[j]) {
        mean += y[j];
        n += 1;
      }
    mean /= std::max(1.0, n);
    double ss = 0;
    for (std::size_t j = 0; j < y.size(); ++j)
      if (!m || (*m)[j]) ss += (y[j] - mean) * (y[j] - mean);
    return 100.0 * (1.0 - s * std::sqrt(n) / std::sqrt(std::max(ss, 1e-300)));
  };
  f.ceiling_q = ceiling(e.q, e.sigma_q, &e.q_valid);
  f.ceiling_i = ceiling(e.i, e.sigma_i, &e.i_valid);
  for (std::size_t j = 0; j < e.size(); ++j) {
    if (e.q_valid[j]) {
      const double r = (tr.q[j] - e.q[j]) / e.sigma_q;
      f.chi2_q += r * r;
      ++f.n_q;
    }
    if (use_current && e.i_valid[j]) {
      const double r = (tr.i[j] - e.i[j]) / e.sigma_i;
      f.chi2_i += r * r;
      ++f.n_i;
    }
  }
  return f;
}

std::vector<std::string> noise_failures(const ChannelFit& nominal, const ResidualTests& T,
                                        const DiagnoseOptions& opt) {
  std::vector<std::string> out;
  const double chi2 = nominal.chi2_q + nominal.chi2_i;
  if (!noise_consistent(chi2, nominal.n_q + nominal.n_i, opt)) out.push_back("chi2");
  if (!(T.ljung_box_z < opt.ljung_box_z) && !(T.ljung_box_rho_rms < opt.ljung_box_min_rho))
    out.push_back("ljung_box");
  if (T.corr_V_z > opt.corr_z && std::abs(T.corr_V_max) > opt.corr_min) out.push_back("corr_V");
  if (T.corr_dVdt_z > opt.corr_z && std::abs(T.corr_dVdt_max) > opt.corr_min)
    out.push_back("corr_dVdt");
  if (T.hold_drift_z > opt.drift_z && T.hold_drift_sigma > opt.drift_min_sigma)
    out.push_back("hold_drift");
  if (T.loop_area_z > opt.loop_z && std::abs(T.loop_area) > opt.loop_min)
    out.push_back("loop_area");
  return out;
}

ExperimentReport locate_record(const Problem& P, const FitRecord& e, bool holdout,
                               const std::vector<double>& z, const DiagnoseOptions& opt) {
  ExperimentReport R;
  const auto tr = simulate(P, e, z.data());
  R.source = e.source;
  R.holdout = holdout;
  R.sigma_q = e.sigma_q;
  R.sigma_i = e.sigma_i;
  R.resolution_q = e.resolution_q_m;
  R.resolution_i = e.resolution_i_A;
  R.native_rate_Hz = e.native_rate_Hz;
  R.fit_rate_Hz = 1.0 / e.dt_s;
  R.masked_fraction = e.masked_fraction;
  R.t = e.t;
  R.v = e.v;
  R.q = e.q;
  R.i = e.i;
  R.q_valid = e.q_valid;
  R.q_nom = tr.q;
  R.i_nom = tr.i;
  R.nominal = channel_fit(e, tr, P.use_current);
  const auto le = opt.load_events.find(e.source);
  const std::vector<LoadEvent> loads =
      le == opt.load_events.end() ? std::vector<LoadEvent>{} : le->second;
  const auto reg = segment_regimes(e.t, e.v, loads);
  std::vector<double> rq(e.size()), ri(e.size());
  for (std::size_t j = 0; j < e.size(); ++j) {
    rq[j] = e.q[j] - tr.q[j];
    ri[j] = e.i_valid[j] ? e.i[j] - tr.i[j] : 0.0;
  }
  R.tests = residual_tests(e.t, e.v, rq, P.use_current ? ri : std::vector<double>{}, e.q_valid,
                           e.sigma_q, reg);
  // Residual statistics over the samples of one regime or band.
  auto add_stats = [&](const std::string& name, const std::vector<int>& label, int g) {
    RegimeStats s;
    s.regime = name;
    double sq2 = 0, si2 = 0, mq = 0, mi = 0;
    for (std::size_t j = 0; j < e.size(); ++j) {
      if (label[j] != g || !e.q_valid[j]) continue;
      ++s.n;
      sq2 += rq[j] * rq[j];
      mq += rq[j];
      si2 += ri[j] * ri[j];
      mi += ri[j];
    }
    if (s.n == 0) return;
    const double nn = static_cast<double>(s.n);
    s.rms_q = std::sqrt(sq2 / nn);
    s.mean_q = mq / nn;
    s.rms_i = std::sqrt(si2 / nn);
    s.mean_i = mi / nn;
    s.rms_q_sigma = s.rms_q / e.sigma_q;
    s.rms_i_sigma = s.rms_i / e.sigma_i;
    R.regimes.push_back(s);
  };
  for (int g = 0; g < kNumRegimes; ++g) add_stats(regime_name(g), reg, g);
  // Frequency bands (overlapping the regimes above).
  const auto bands = frequency_bands(e.t, e.v);
  add_stats("low_frequency", bands, 1);
  add_stats("high_frequency", bands, 2);
  if (!loads.empty()) R.load_segments = load_segments(e, loads, rq);
  R.noise_failures = noise_failures(R.nominal, R.tests, opt);
  R.consistent_with_noise = R.noise_failures.empty();
  return R;
}

Location locate(const Baseline& B, const DiagnoseOptions& opt, const Progress& say) {
  Location L;
  std::vector<std::pair<const FitRecord*, bool>> all;
  for (const auto& d : B.P.fit) all.push_back({&d, false});
  for (const auto& d : B.P.hold) all.push_back({&d, true});
  L.experiments.resize(all.size());
  parallel_for(all.size(), opt.num_threads, [&](std::size_t k) {
    L.experiments[k] = locate_record(B.P, *all[k].first, all[k].second, B.fit.z, opt);
  });
  for (const auto& R : L.experiments) {
    char b[600];
    std::string fails;
    for (const auto& f : R.noise_failures) fails += (fails.empty() ? "" : ",") + f;
    std::snprintf(
        b, sizeof b,
        "  %s%s: fit q %.2f %% (ceiling %.2f), i %.2f %% (ceiling %.2f); Ljung-Box z %.1f, "
        "corr(r,V) %.2f, corr(r,dV/dt) %.2f, hold drift %.2g m/s (z %.1f), loop %.3f (z %.1f)  "
        "%s%s",
        R.source.c_str(), R.holdout ? " [held out]" : "", R.nominal.fit_q, R.nominal.ceiling_q,
        R.nominal.fit_i, R.nominal.ceiling_i, R.tests.ljung_box_z, R.tests.corr_V_max,
        R.tests.corr_dVdt_max, R.tests.hold_drift_m_per_s, R.tests.hold_drift_z, R.tests.loop_area,
        R.tests.loop_area_z,
        R.consistent_with_noise ? "(consistent with noise)" : "not noise: ", fails.c_str());
    say(b);
  }
  // The total and every channel on its own.
  const auto &f = B.fit.fit, &h = B.fit.hold;
  L.consistent = noise_consistent(B.chi2_total, f.n() + h.n(), opt) &&
                 noise_consistent(f.q + h.q, f.nq + h.nq, opt) &&
                 noise_consistent(f.i + h.i, f.ni + h.ni, opt);
  for (const auto& R : L.experiments) L.consistent = L.consistent && R.consistent_with_noise;
  return L;
}

}  // namespace hasel::discrepancy::stages
