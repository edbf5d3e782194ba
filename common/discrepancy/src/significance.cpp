// Stage "decide", part 2: whether the best candidate matters and is determined by the data.
// Practical significance (its contribution to the prediction, against the noise, the sensor
// resolution, the user's tolerance and the parameter's engineering tolerance), bounds and
// relative standard errors, and whether what is left once it is added is consistent with the
// noise on every channel.
#include <algorithm>
#include <cmath>
#include <cstdio>

#include "hasel/discrepancy/stages.hpp"

namespace hasel::discrepancy::stages {
namespace {

std::string num(double x) {
  char b[32];
  std::snprintf(b, sizeof b, "%.4g", x);
  return b;
}

}  // namespace

double neutral_of(EffectParamId id) { return id == EffectParamId::kMassScale ? 1.0 : 0.0; }

double excess_of(const Chi2& fit, const Chi2& hold) {
  const double eq = fit.q + hold.q - static_cast<double>(fit.nq + hold.nq);
  const double ei = fit.i + hold.i - static_cast<double>(fit.ni + hold.ni);
  return std::max(0.0, eq) + std::max(0.0, ei);
}

double explained_fraction(double excess_before, double excess_after, double floor) {
  return std::max(0.0, excess_before - excess_after) / std::max(excess_before, floor);
}

double practical_threshold(double sigma, double resolution, double tolerance,
                           const DiagnoseOptions& opt) {
  return std::max({opt.min_contribution_sigma * sigma, resolution, tolerance});
}

Significance significance(const Job& j, const DiagnoseOptions& opt) {
  Significance s;
  const auto& info = effect_info(j.effect);
  // The problem without the new effect: the same fitted values, the effect off and neutral.
  Problem off = j.Q;
  off.base_e.active &= ~(1u << static_cast<int>(j.effect));
  std::vector<FreeP> fp;
  std::vector<double> z;
  for (std::size_t k = 0; k < j.Q.fp.size(); ++k) {
    const auto& f = j.Q.fp[k];
    bool mine = false;
    for (const auto& pi : info.params) mine = mine || (!f.nominal && f.eid == pi.id);
    if (mine) {
      off.base_e[f.eid] = EffectParams{}[f.eid];
      continue;
    }
    fp.push_back(f);
    z.push_back(j.fo.z[k]);
  }
  off.fp = fp;
  auto contribution = [&](const FitRecord& d) {
    const auto a = simulate(j.Q, d, j.fo.z.data());
    const auto b = simulate(off, d, z.data());
    double sq = 0, si = 0, nq = 0, ni = 0;
    for (std::size_t k = 0; k < d.size(); ++k) {
      if (d.q_valid[k]) {
        sq += (a.q[k] - b.q[k]) * (a.q[k] - b.q[k]);
        nq += 1;
      }
      if (j.Q.use_current && d.i_valid[k]) {
        si += (a.i[k] - b.i[k]) * (a.i[k] - b.i[k]);
        ni += 1;
      }
    }
    const double rq = std::sqrt(sq / std::max(1.0, nq)), ri = std::sqrt(si / std::max(1.0, ni));
    if (rq / d.sigma_q > s.contribution_q_sigma) {
      s.contribution_q_sigma = rq / d.sigma_q;
      s.contribution_q_m = rq;
    }
    if (ni > 0 && ri / d.sigma_i > s.contribution_i_sigma) {
      s.contribution_i_sigma = ri / d.sigma_i;
      s.contribution_i_A = ri;
    }
    const bool q_ok = rq > practical_threshold(d.sigma_q, d.resolution_q_m, opt.tolerance_q_m, opt);
    const bool i_ok =
        ni > 0 && ri > practical_threshold(d.sigma_i, d.resolution_i_A, opt.tolerance_i_A, opt);
    return q_ok || i_ok;
  };
  bool any = false;
  for (const auto& d : j.Q.fit) any = contribution(d) || any;
  for (const auto& d : j.Q.hold) any = contribution(d) || any;
  if (!any) {
    s.practical = false;
    s.notes.push_back(
        info.name + " changes the prediction by at most " + num(s.contribution_q_sigma) +
        " sigma rms on q" +
        (j.Q.use_current ? " and " + num(s.contribution_i_sigma) + " sigma on i" : "") +
        ": below the practical threshold (the larger of " + num(opt.min_contribution_sigma) +
        " sigma, the sensor resolution and the tolerance)");
  }
  // Which of the effect's shape parameters vanish (within the bound rule's sigmas of their
  // neutral value): that member of the family, reported, not a reason to call it undetermined.
  std::vector<bool> vanished(info.params.size(), false);
  for (std::size_t k = 0; k < j.Q.fp.size(); ++k)
    for (std::size_t a = 0; a < info.params.size(); ++a)
      if (!j.Q.fp[k].nominal && j.Q.fp[k].eid == info.params[a].id && info.params[a].may_vanish) {
        const double v = j.fo.z[k] * j.Q.fp[k].scale;
        vanished[a] =
            std::abs(v - neutral_of(info.params[a].id)) <= opt.bound_sigmas * j.fo.sigma[k];
      }
  std::size_t determined = 0, own = 0;
  for (std::size_t k = 0; k < j.Q.fp.size(); ++k) {
    const auto& f = j.Q.fp[k];
    const EffectParamInfo* pi = nullptr;
    std::size_t a = 0;
    for (std::size_t b = 0; b < info.params.size(); ++b)
      if (!f.nominal && f.eid == info.params[b].id) {
        pi = &info.params[b];
        a = b;
      }
    if (!pi) continue;
    ++own;
    const double v = j.fo.z[k] * f.scale, sd = j.fo.sigma[k];
    if (vanished[a] || (pi->companion >= 0 && vanished[static_cast<std::size_t>(pi->companion)])) {
      s.notes.push_back(f.name + " = " + num(v) + " +- " + num(sd) +
                        (vanished[a]
                             ? " is consistent with " + num(neutral_of(pi->id)) +
                                   ": that term is absent (a member of the family without it)"
                             : ": its term's strength is consistent with 0, so it is not "
                               "determined and not needed"));
      continue;
    }
    ++determined;
    const double range = f.hi - f.lo;
    const double near = std::max(opt.bound_sigmas * sd, 1e-6 * range);
    const bool at_lo = std::isfinite(f.lo) && v - f.lo <= near && f.lo != neutral_of(pi->id);
    const bool at_hi = std::isfinite(f.hi) && f.hi - v <= near;
    const double dev = std::abs(v - neutral_of(pi->id));
    if (at_lo || at_hi) {
      s.identifiable = false;
      const double b = at_hi ? f.hi : f.lo;
      s.bounds.push_back({f.name, v, b, at_hi});
      s.notes.push_back(f.name + " = " + num(v) + " +- " + num(sd) + " is at (within " +
                        num(opt.bound_sigmas) + " sigma of) its " + (at_hi ? "upper" : "lower") +
                        " bound " + num(b) + ": not named; a wider bound or " +
                        probe_experiment(j.effect) + " would decide");
    } else if (!(sd <= opt.max_rel_se * dev)) {
      s.identifiable = false;
      s.notes.push_back(f.name + " = " + num(v) + " +- " + num(sd) + ": relative standard error " +
                        num(dev > 0 ? sd / dev : INFINITY) + " above " + num(opt.max_rel_se) +
                        ": not determined by these records; " + probe_experiment(j.effect) +
                        " would decide");
    }
    if (pi->tolerance > 0 && dev <= pi->tolerance) {
      s.practical = false;
      s.notes.push_back(f.name + " = " + num(v) + " differs from its nominal " +
                        num(neutral_of(pi->id)) + " by " + num(dev) +
                        ", within its engineering tolerance " + num(pi->tolerance));
    }
  }
  if (own > 0 && determined == 0) {
    s.identifiable = false;
    s.notes.push_back(info.name + ": every parameter is consistent with its neutral value; " +
                      probe_experiment(j.effect) + " would decide");
  }
  return s;
}

bool remainder_consistent(const Chi2& fit, const Chi2& hold, const DiagnoseOptions& opt,
                          std::string* why, const Chi2& floor_fit, const Chi2& floor_hold) {
  bool ok = true;
  auto check = [&](double chi2, double floor, std::size_t n, const char* what) {
    if (n == 0) return;
    const double nn = static_cast<double>(n);
    const double red = (chi2 - std::max(0.0, floor)) / nn;
    const double lim = 1.0 + std::max(opt.remainder_tolerance, 5.0 * std::sqrt(2.0 / nn));
    if (red > lim) {
      ok = false;
      if (why)
        *why += std::string(why->empty() ? "" : ", ") + what + " chi2/n " + num(chi2 / nn) +
                (floor > 0 ? " (input sampling alone " + num(floor / nn) + ")" : std::string());
    }
  };
  check(fit.q, floor_fit.q, fit.nq, "fit q");
  check(fit.i, floor_fit.i, fit.ni, "fit i");
  check(hold.q, floor_hold.q, hold.nq, "held-out q");
  check(hold.i, floor_hold.i, hold.ni, "held-out i");
  return ok;
}

namespace {

/// V re-interpolated linearly (in t) from every `step`-th sample (the samples after the last
/// anchor keep their values).
FitRecord coarser_input(const FitRecord& R, std::size_t step) {
  FitRecord H = R;
  for (std::size_t a = 0; a + step < R.size(); a += step) {
    const std::size_t b = a + step;
    const double dt = R.t[b] - R.t[a];
    for (std::size_t k = a + 1; k < b; ++k) {
      const double w = dt > 0 ? (R.t[k] - R.t[a]) / dt : 0.5;
      H.v[k] = R.v[a] + w * (R.v[b] - R.v[a]);
    }
  }
  return H;
}

}  // namespace

Chi2 input_sampling_floor(const Problem& P, const std::vector<FitRecord>& set, const double* z) {
  Chi2 c;
  for (const auto& R : set) {
    if (R.size() < 9) continue;
    const auto h = simulate(P, R, z), h2 = simulate(P, coarser_input(R, 2), z),
               h4 = simulate(P, coarser_input(R, 4), z);
    double d2q = 0, d4q = 0;
    std::size_t nq = 0, ni = 0;
    for (std::size_t k = 0; k < R.size(); ++k) {
      if (R.q_valid[k]) {
        d2q += std::pow((h2.q[k] - h.q[k]) / R.sigma_q, 2);
        d4q += std::pow((h4.q[k] - h.q[k]) / R.sigma_q, 2);
        ++nq;
      }
      if (P.use_current && R.i_valid[k]) ++ni;
    }
    // e_h^2 = d2 / (2^p - 1)^2, 2^p = sqrt(d4 / d2) - 1 in [2, 4].
    auto floor_of = [](double d2, double d4) {
      if (!(d2 > 0) || !std::isfinite(d2) || !std::isfinite(d4)) return 0.0;
      const double r = std::clamp(std::sqrt(d4 / d2) - 1.0, 2.0, 4.0);
      return d2 / ((r - 1.0) * (r - 1.0));
    };
    // A held input (V constant between samples) is exact as sampled: no floor.
    if (!R.input_hold) c.q += floor_of(d2q, d4q);
    c.nq += nq;
    // The current is the mean over each sample interval: its capacitive part depends on V at
    // the sample instants only (the charge is a function of V), not on V between them, so the
    // coarser inputs say nothing about its error; no floor on the current.
    c.ni += ni;
  }
  return c;
}

bool practically_clean(const std::vector<ExperimentReport>& experiments,
                       const DiagnoseOptions& opt) {
  auto ok = [&](double chi2, std::size_t n, double sigma, double res, double tol) {
    if (n == 0) return true;
    const double excess_rms = sigma * std::sqrt(std::max(0.0, chi2 / static_cast<double>(n) - 1.0));
    return excess_rms <= practical_threshold(sigma, res, tol, opt);
  };
  for (const auto& R : experiments) {
    if (!ok(R.nominal.chi2_q, R.nominal.n_q, R.sigma_q, R.resolution_q, opt.tolerance_q_m))
      return false;
    if (!ok(R.nominal.chi2_i, R.nominal.n_i, R.sigma_i, R.resolution_i, opt.tolerance_i_A))
      return false;
  }
  return true;
}

}  // namespace hasel::discrepancy::stages
