#include "hasel/discrepancy/fit_rate.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>

namespace hasel::discrepancy {
namespace {

/// Odd factors tried by the automatic choice (roughly geometric).
const std::vector<int>& factor_ladder() {
  static const std::vector<int> k{3, 5, 7, 9, 11, 15, 21, 25, 31, 41, 51, 61, 81, 101, 151, 201};
  return k;
}

struct Reference {
  std::vector<double> q, i;
};

/// The decimation operator applied to a noise-free native trajectory.
Reference decimate_trajectory(const AugTrajectory<double>& tr, int f) {
  const std::size_t n = tr.q.size(), nb = n / static_cast<std::size_t>(f);
  const long c = (f - 1) / 2;
  Reference r;
  r.q.resize(nb);
  r.i.resize(nb);
  for (std::size_t k = 0; k < nb; ++k) {
    const long base = static_cast<long>(k) * f;
    double sq = 0, si = 0;
    int ni = 0;
    for (long u = 0; u < f; ++u) sq += tr.q[static_cast<std::size_t>(base + u)];
    for (long j = base - c; j <= base + c; ++j)
      if (j >= 0) {
        si += tr.i[static_cast<std::size_t>(j)];
        ++ni;
      }
    r.q[k] = sq / f;
    r.i[k] = si / std::max(1, ni);
  }
  return r;
}

void dilate(std::vector<std::uint8_t>& bad) {
  std::vector<std::uint8_t> o(bad);
  for (std::size_t k = 0; k < bad.size(); ++k)
    if (bad[k]) {
      if (k > 0) o[k - 1] = 1;
      if (k + 1 < bad.size()) o[k + 1] = 1;
    }
  bad.swap(o);
}

}  // namespace

FitRecord decimate_record(const identify::PreparedExperiment& e, const std::vector<double>& i,
                          double sigma_i, int f) {
  if (f < 1 || f % 2 == 0) throw std::invalid_argument("decimate_record: factor must be odd");
  FitRecord r;
  r.source = e.source;
  r.mass_kg = e.mass_kg;
  r.native_rate_Hz = 1.0 / e.dt_s;
  r.factor = f;
  r.dt_s = e.dt_s * f;
  r.curvature_weight = (static_cast<double>(f) * f - 1.0) / (24.0 * f * f);
  const std::size_t n = e.size(), nb = n / static_cast<std::size_t>(f);
  const long c = (f - 1) / 2;
  r.t.resize(nb);
  r.v.resize(nb);
  r.q.resize(nb);
  r.i.resize(nb);
  r.q_valid.assign(nb, 0);
  r.i_valid.assign(nb, 1);
  for (std::size_t k = 0; k < nb; ++k) {
    const long base = static_cast<long>(k) * f;
    const auto mid = static_cast<std::size_t>(base + c);
    r.t[k] = e.t[mid];
    r.v[k] = e.v[mid];
    double sq = 0, si = 0;
    int nq = 0, ni = 0;
    for (long u = 0; u < f; ++u) {
      const auto j = static_cast<std::size_t>(base + u);
      if (e.q_valid[j]) {
        sq += e.q[j];
        ++nq;
      }
    }
    for (long j = base - c; j <= base + c; ++j)
      if (j >= 0) {
        si += i[static_cast<std::size_t>(j)];
        ++ni;
      }
    r.q_valid[k] = 2 * nq >= f;
    r.q[k] = nq > 0 ? sq / nq : e.q[mid];
    r.i[k] = si / std::max(1, ni);
  }
  // Input pre-distortion: the integrator sees V linear between the coarse samples; shift each
  // sample by the mean of the adjacent intervals' deficits d_k = (mean of the native V over
  // [t_k, t_k+1]) - (V_k + V_k+1)/2, so that the coarse input keeps the native input's integral
  // (for smooth V, -dt^2 V''/12 per sample; at a kink between coarse samples the correction is
  // spread over three intervals).
  if (f > 1 && nb > 2) {
    std::vector<double> d(nb - 1, 0.0);
    for (std::size_t k = 0; k + 1 < nb; ++k) {
      const std::size_t a = k * static_cast<std::size_t>(f) + static_cast<std::size_t>(c);
      const std::size_t b = a + static_cast<std::size_t>(f);
      double m = 0;
      for (std::size_t j = a; j < b; ++j) m += 0.5 * (e.v[j] + e.v[j + 1]);
      d[k] = m / f - 0.5 * (e.v[a] + e.v[b]);
    }
    for (std::size_t k = 0; k < nb; ++k) {
      const double dl = k > 0 ? d[k - 1] : d[0];
      const double dr = k + 1 < nb ? d[k] : d[nb - 2];
      r.v[k] += 0.5 * (dl + dr);
    }
  }
  r.sigma_q = std::max(e.sigma_q_m, 1e-12) / std::sqrt(static_cast<double>(f));
  r.sigma_i = std::max(sigma_i, 1e-15) / std::sqrt(static_cast<double>(f));
  return r;
}

FitRecord make_fit_record(const identify::PreparedExperiment& e, const std::vector<double>& i,
                          double sigma_i, const model::ModelParams& p, const EffectParams& effects,
                          const AugOptions& integ, bool use_current, const FitRateOptions& opt,
                          std::string* log, const std::vector<LoadEvent>& loads) {
  const double rate = 1.0 / e.dt_s;
  auto say = [&](const FitRecord& r, const char* how) {
    if (!log) return;
    char b[300];
    std::snprintf(b, sizeof b,
                  "%s: %zu samples at %.0f Hz -> fit at %.1f Hz (factor %d, %s), %zu samples, %.2f "
                  "%% masked, decimation error rms %.3f / %.3f sigma (q / i)",
                  r.source.c_str(), e.size(), rate, 1.0 / r.dt_s, r.factor, how, r.size(),
                  100 * r.masked_fraction, r.err_rms_q, r.err_rms_i);
    *log = b;
  };
  // Every record carries the load schedule its simulations apply.
  auto decimate = [&](int f) {
    FitRecord r = decimate_record(e, i, sigma_i, f);
    r.loads = loads;
    return r;
  };
  std::string tried;
  if (opt.rate_Hz < 0) {
    auto r = decimate(1);
    say(r, "native");
    return r;
  }
  if (opt.rate_Hz > 0) {
    int f = std::max(1, static_cast<int>(std::floor(rate / opt.rate_Hz + 1e-9)));
    if (f % 2 == 0) --f;
    auto r = decimate(std::max(1, f));
    say(r, "fixed");
    return r;
  }
  std::vector<int> tries;
  for (int f : factor_ladder())
    if (rate / f >= opt.min_rate_Hz && e.size() / static_cast<std::size_t>(f) >= opt.min_samples)
      tries.push_back(f);
  std::reverse(tries.begin(), tries.end());
  if (tries.empty()) {
    auto r = decimate(1);
    say(r, "native: too short to decimate");
    return r;
  }
  const auto native =
      simulate_record<double>(p, effects, e.mass_kg, e.t, e.v, e.dt_s, 0.0, integ, false, loads);
  for (int f : tries) {
    FitRecord r = decimate(f);
    const auto ref = decimate_trajectory(native, f);
    const auto tr = simulate_record<double>(p, effects, r.mass_kg, r.t, r.v, r.dt_s,
                                            r.curvature_weight, integ, true, loads);
    const std::size_t nb = r.size();
    std::vector<std::uint8_t> bq(nb, 0), bi(nb, 0);
    std::vector<double> eq(nb), ei(nb);
    for (std::size_t k = 0; k < nb; ++k) {
      eq[k] = (tr.q[k] - ref.q[k]) / r.sigma_q;
      ei[k] = (tr.i[k] - ref.i[k]) / r.sigma_i;
      bq[k] = !(std::abs(eq[k]) <= opt.mask_sigma);
      bi[k] = use_current && !(std::abs(ei[k]) <= opt.mask_sigma);
    }
    dilate(bq);
    dilate(bi);
    double sq = 0, si = 0;
    std::size_t nq = 0, ni = 0, masked = 0;
    for (std::size_t k = 0; k < nb; ++k) {
      masked += bq[k] || bi[k];
      if (!bq[k]) {
        sq += eq[k] * eq[k];
        ++nq;
      }
      if (!bi[k]) {
        si += ei[k] * ei[k];
        ++ni;
      }
    }
    r.masked_fraction =
        static_cast<double>(masked) / static_cast<double>(std::max<std::size_t>(1, nb));
    r.err_rms_q = std::sqrt(sq / static_cast<double>(std::max<std::size_t>(1, nq)));
    r.err_rms_i =
        use_current ? std::sqrt(si / static_cast<double>(std::max<std::size_t>(1, ni))) : 0.0;
    if (log) {
      char b[200];
      std::snprintf(
          b, sizeof b, "[f %d: masked %.2f %%, rms %.3f / %.3f, max %.3g / %.3g] ", f,
          100 * r.masked_fraction, r.err_rms_q, r.err_rms_i,
          std::abs(*std::max_element(eq.begin(), eq.end(),
                                     [](double x, double y) { return std::abs(x) < std::abs(y); })),
          std::abs(*std::max_element(
              ei.begin(), ei.end(), [](double x, double y) { return std::abs(x) < std::abs(y); })));
      tried += b;
    }
    if (r.masked_fraction <= opt.max_masked && r.err_rms_q <= opt.max_rms_sigma &&
        r.err_rms_i <= opt.max_rms_sigma) {
      for (std::size_t k = 0; k < nb; ++k) {
        if (bq[k]) r.q_valid[k] = 0;
        if (bi[k]) r.i_valid[k] = 0;
      }
      say(r, "validated on the nominal model");
      if (log && getenv("HASEL_FIT_RATE_DEBUG")) *log += " " + tried;
      return r;
    }
  }
  auto r = decimate(1);
  say(r, "native: no coarser rate reproduces the nominal model");
  if (log) *log += " " + tried;
  return r;
}

}  // namespace hasel::discrepancy
