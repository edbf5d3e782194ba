#include "hasel/discrepancy/diagnose.hpp"

#include <ceres/ceres.h>

#include <Eigen/Dense>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <numeric>
#include <random>
#include <sstream>

namespace hasel::discrepancy {
namespace {

using identify::PreparedExperiment;
using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

double median(std::vector<double> x) {
  if (x.empty()) return 0.0;
  const auto mid = x.begin() + static_cast<long>(x.size() / 2);
  std::nth_element(x.begin(), mid, x.end());
  return *mid;
}

/// Current with an offset taken only where the true current is zero in every catalogue effect:
/// quiet samples at (near) zero voltage. identify's offset also uses DC holds, where leakage
/// carries a real current.
std::vector<double> corrected_current(const PreparedExperiment& e) {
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

struct FreeP {
  bool nominal = false;
  identify::Param nid{};
  EffectParamId eid{};
  double lo = -INFINITY, hi = INFINITY, scale = 1;
  std::string name;
};

struct Data {
  const PreparedExperiment* e;
  std::vector<double> i;  // corrected current
  double sq, si;
};

struct Problem {
  std::vector<Data> fit, hold;
  model::ModelParams base_p;
  EffectParams base_e;
  std::vector<FreeP> fp;
  bool use_current = true;
  AugOptions integ;
};

template <typename T>
void apply(const Problem& P, const T* z, model::ModelParamsT<T>& p, EffectParamsT<T>& e) {
  p = P.base_p.cast<T>();
  e = P.base_e.map<T>([](double x) { return T(x); });
  for (std::size_t k = 0; k < P.fp.size(); ++k) {
    const T val = z[k] * T(P.fp[k].scale);
    if (P.fp[k].nominal) identify::param_ref(p, P.fp[k].nid) = val;
    else e[P.fp[k].eid] = val;
  }
}

template <typename T>
AugTrajectory<T> simulate(const Problem& P, const Data& d, const T* z) {
  model::ModelParamsT<T> p;
  EffectParamsT<T> e;
  apply(P, z, p, e);
  return simulate_augmented<T>(p, e, d.e->mass_kg, d.e->t, d.e->v, P.integ);
}

template <typename T>
bool residuals(const Problem& P, const Data& d, const T* z, T* r) {
  const auto tr = simulate(P, d, z);
  const std::size_t n = d.e->size();
  for (std::size_t j = 0; j < n; ++j) {
    r[j] = d.e->q_valid[j] ? (tr.q[j] - T(d.e->q[j])) / T(d.sq) : T(0);
    if (P.use_current) r[n + j] = (tr.i[j] - T(d.i[j])) / T(d.si);
  }
  for (std::size_t j = 0; j < (P.use_current ? 2 : 1) * n; ++j)
    if (!std::isfinite(identify::detail::value_of(r[j]))) return false;
  return true;
}

class ExpCost : public ceres::CostFunction {
 public:
  ExpCost(const Problem& P, const Data& d) : P_(P), d_(d) {
    set_num_residuals(static_cast<int>((P.use_current ? 2 : 1) * d.e->size()));
    mutable_parameter_block_sizes()->push_back(static_cast<int>(P.fp.size()));
  }
  bool Evaluate(double const* const* par, double* res, double** jac) const override {
    const int nf = static_cast<int>(P_.fp.size());
    if (!jac || !jac[0]) return residuals<double>(P_, d_, par[0], res);
    if (nf <= 2) return jet<2>(par[0], res, jac[0]);
    if (nf <= 4) return jet<4>(par[0], res, jac[0]);
    if (nf <= 8) return jet<8>(par[0], res, jac[0]);
    return jet<16>(par[0], res, jac[0]);
  }

 private:
  template <int N>
  bool jet(const double* z, double* res, double* J) const {
    using Jt = ceres::Jet<double, N>;
    const int nf = static_cast<int>(P_.fp.size());
    std::vector<Jt> zj(nf);
    for (int k = 0; k < nf; ++k) zj[k] = Jt(z[k], k);
    std::vector<Jt> r(num_residuals());
    if (!residuals<Jt>(P_, d_, zj.data(), r.data())) return false;
    for (int j = 0; j < num_residuals(); ++j) {
      res[j] = r[j].a;
      for (int k = 0; k < nf; ++k) J[j * nf + k] = r[j].v[k];
    }
    return true;
  }
  const Problem& P_;
  const Data& d_;
};

struct Chi2 {
  double q = 0, i = 0;
  std::size_t nq = 0, ni = 0;
  double total() const { return q + i; }
  std::size_t n() const { return nq + ni; }
};

Chi2 chi2_of(const Problem& P, const std::vector<Data>& set, const double* z) {
  Chi2 c;
  for (const auto& d : set) {
    const auto tr = simulate<double>(P, d, z);
    for (std::size_t j = 0; j < d.e->size(); ++j) {
      if (d.e->q_valid[j]) {
        const double r = (tr.q[j] - d.e->q[j]) / d.sq;
        c.q += r * r;
        ++c.nq;
      }
      if (P.use_current) {
        const double r = (tr.i[j] - d.i[j]) / d.si;
        c.i += r * r;
        ++c.ni;
      }
    }
  }
  if (!std::isfinite(c.q) || !std::isfinite(c.i)) c.q = c.i = 1e300;
  return c;
}

struct FitOut {
  std::vector<double> z, sigma;  // SI sigma
  Chi2 fit, hold;
};

FitOut run_fit(const Problem& P, const std::vector<std::vector<double>>& starts,
               const DiagnoseOptions& opt, const std::string& label) {
  const int nf = static_cast<int>(P.fp.size());
  // Screen the starts with one cheap simulation each, optimise the best few.
  std::vector<std::pair<double, std::size_t>> screened;
  for (std::size_t s = 0; s < starts.size(); ++s)
    screened.push_back({chi2_of(P, P.fit, starts[s].data()).total(), s});
  std::sort(screened.begin(), screened.end());
  FitOut best;
  double best_cost = INFINITY;
  const int nopt = std::min<int>(opt.optimise_starts, static_cast<int>(screened.size()));
  for (int s = 0; s < nopt; ++s) {
    std::vector<double> z = starts[screened[static_cast<std::size_t>(s)].second];
    if (nf > 0) {
      ceres::Problem prob;
      for (const auto& d : P.fit) prob.AddResidualBlock(new ExpCost(P, d), nullptr, z.data());
      for (int k = 0; k < nf; ++k) {
        if (std::isfinite(P.fp[k].lo)) prob.SetParameterLowerBound(z.data(), k, P.fp[k].lo / P.fp[k].scale);
        if (std::isfinite(P.fp[k].hi)) prob.SetParameterUpperBound(z.data(), k, P.fp[k].hi / P.fp[k].scale);
      }
      ceres::Solver::Options so;
      so.max_num_iterations = opt.max_iterations;
      so.num_threads = opt.num_threads;
      so.linear_solver_type = ceres::DENSE_QR;
      so.function_tolerance = 1e-8;
      so.parameter_tolerance = 1e-9;
      ceres::Solver::Summary sum;
      ceres::Solve(so, &prob, &sum);
      if (opt.progress) {
        char buf[256];
        std::snprintf(buf, sizeof buf, "    %-20s start %d/%d: %d iterations, chi2 %.6g -> %.6g",
                      label.c_str(), s + 1, nopt, static_cast<int>(sum.iterations.size()),
                      2 * sum.initial_cost, 2 * sum.final_cost);
        opt.progress(buf);
      }
      if (sum.final_cost < best_cost) {
        best_cost = sum.final_cost;
        best.z = z;
      }
    } else {
      best.z = z;
      break;
    }
  }
  best.fit = chi2_of(P, P.fit, best.z.data());
  best.hold = chi2_of(P, P.hold, best.z.data());
  // Covariance: (J^T J)^-1 scaled by max(1, chi2_red), from the exact Jacobian at the optimum.
  best.sigma.assign(static_cast<std::size_t>(nf), 0.0);
  if (nf > 0) {
    Eigen::MatrixXd JtJ = Eigen::MatrixXd::Zero(nf, nf);
    for (const auto& d : P.fit) {
      ExpCost c(P, d);
      std::vector<double> r(static_cast<std::size_t>(c.num_residuals()));
      std::vector<double> J(r.size() * static_cast<std::size_t>(nf));
      const double* pp[1] = {best.z.data()};
      double* jj[1] = {J.data()};
      if (!c.Evaluate(pp, r.data(), jj)) continue;
      Eigen::Map<Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>> Jm(
          J.data(), static_cast<long>(r.size()), nf);
      JtJ += Jm.transpose() * Jm;
    }
    Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> es(JtJ);
    const double emax = es.eigenvalues().maxCoeff();
    Eigen::VectorXd inv = es.eigenvalues();
    for (int k = 0; k < nf; ++k) inv[k] = inv[k] > 1e-14 * emax && inv[k] > 0 ? 1.0 / inv[k] : INFINITY;
    const Eigen::MatrixXd C = es.eigenvectors() * inv.asDiagonal() * es.eigenvectors().transpose();
    const double chi2r = best.fit.total() / std::max<double>(1.0, double(best.fit.n()) - nf);
    for (int k = 0; k < nf; ++k)
      best.sigma[static_cast<std::size_t>(k)] =
          std::sqrt(std::max(0.0, C(k, k)) * std::max(1.0, chi2r)) * P.fp[static_cast<std::size_t>(k)].scale;
  }
  return best;
}

ChannelFit channel_fit(const Data& d, const AugTrajectory<double>& tr, bool use_current) {
  ChannelFit f;
  const auto& e = *d.e;
  f.fit_q = identify::fit_percent(e.q, tr.q, &e.q_valid);
  f.fit_i = identify::fit_percent(d.i, tr.i);
  auto ceiling = [](const std::vector<double>& y, double s, const std::vector<std::uint8_t>* m) {
    double mean = 0, n = 0;
    for (std::size_t j = 0; j < y.size(); ++j)
      if (!m || (*m)[j]) { mean += y[j]; n += 1; }
    mean /= std::max(1.0, n);
    double ss = 0;
    for (std::size_t j = 0; j < y.size(); ++j)
      if (!m || (*m)[j]) ss += (y[j] - mean) * (y[j] - mean);
    return 100.0 * (1.0 - s * std::sqrt(n) / std::sqrt(std::max(ss, 1e-300)));
  };
  f.ceiling_q = ceiling(e.q, d.sq, &e.q_valid);
  f.ceiling_i = ceiling(d.i, d.si, nullptr);
  for (std::size_t j = 0; j < e.size(); ++j) {
    if (e.q_valid[j]) {
      const double r = (tr.q[j] - e.q[j]) / d.sq;
      f.chi2_q += r * r;
      ++f.n_q;
    }
    if (use_current) {
      const double r = (tr.i[j] - d.i[j]) / d.si;
      f.chi2_i += r * r;
      ++f.n_i;
    }
  }
  return f;
}

bool noise_consistent(double chi2, std::size_t n, const DiagnoseOptions& opt) {
  if (n == 0) return true;
  const double red = chi2 / static_cast<double>(n);
  return red <= 1.0 + std::max(opt.noise_tolerance, 5.0 * std::sqrt(2.0 / static_cast<double>(n)));
}

const char* regime_name(int r) {
  static const char* k[] = {"rest", "rising", "falling", "holding", "zero_after"};
  return k[r];
}

}  // namespace

std::vector<int> segment_regimes(const std::vector<double>& t, const std::vector<double>& v) {
  const std::size_t n = v.size();
  std::vector<int> reg(n, 0);
  if (n < 3) return reg;
  const double dt = (t.back() - t.front()) / static_cast<double>(n - 1);
  const int hw = std::max(1, static_cast<int>(std::lround(0.01 / dt)));  // 20 ms smoothing
  std::vector<double> vs(n);
  for (std::size_t j = 0; j < n; ++j) {
    double s = 0;
    int c = 0;
    for (int k = -hw; k <= hw; ++k) {
      const long jj = static_cast<long>(j) + k;
      if (jj >= 0 && jj < static_cast<long>(n)) { s += v[static_cast<std::size_t>(jj)]; ++c; }
    }
    vs[j] = s / c;
  }
  double vmax = 0;
  for (double x : v) vmax = std::max(vmax, std::abs(x));
  std::vector<double> vd(n, 0.0), noise;
  for (std::size_t j = 1; j + 1 < n; ++j) vd[j] = (vs[j + 1] - vs[j - 1]) / (2 * dt);
  const double thr = std::max(0.05 * vmax, 1e-9);  // 5 % of full scale per second
  bool actuated = false;
  for (std::size_t j = 0; j < n; ++j) {
    if (std::abs(v[j]) > 0.2 * vmax) actuated = true;
    if (vd[j] > thr) reg[j] = 1;
    else if (vd[j] < -thr) reg[j] = 2;
    else if (std::abs(vs[j]) < 0.05 * vmax) reg[j] = actuated ? 4 : 0;
    else reg[j] = 3;
  }
  return reg;
}

ResidualTests residual_tests(const std::vector<double>& t, const std::vector<double>& v,
                             const std::vector<double>& rq, const std::vector<double>& ri,
                             const std::vector<std::uint8_t>& valid, double sigma_q,
                             const std::vector<int>& regime) {
  ResidualTests o;
  const std::size_t n = rq.size();
  if (n < 30) return o;
  const double dt = (t.back() - t.front()) / static_cast<double>(n - 1);
  std::vector<double> r(n);
  double mean = 0, cnt = 0;
  for (std::size_t j = 0; j < n; ++j)
    if (valid[j]) { mean += rq[j]; cnt += 1; }
  mean /= std::max(1.0, cnt);
  for (std::size_t j = 0; j < n; ++j) r[j] = valid[j] ? rq[j] - mean : 0.0;
  double c0 = 0;
  for (double x : r) c0 += x * x;
  const int L = o.ljung_box_lags;
  double Q = 0;
  for (int k = 1; k <= L && static_cast<std::size_t>(k) < n; ++k) {
    double ck = 0;
    for (std::size_t j = static_cast<std::size_t>(k); j < n; ++j) ck += r[j] * r[j - static_cast<std::size_t>(k)];
    const double rho = c0 > 0 ? ck / c0 : 0;
    Q += rho * rho / static_cast<double>(n - static_cast<std::size_t>(k));
  }
  Q *= static_cast<double>(n) * static_cast<double>(n + 2);
  o.ljung_box_Q = Q;
  o.ljung_box_z = (Q - L) / std::sqrt(2.0 * L);
  // Cross-correlations with V and dV/dt.
  std::vector<double> vd(n, 0.0);
  for (std::size_t j = 1; j + 1 < n; ++j) vd[j] = (v[j + 1] - v[j - 1]) / (2 * dt);
  auto corr = [&](const std::vector<double>& a, const std::vector<double>& x, long lag) {
    double ma = 0, mx = 0, c = 0;
    for (std::size_t j = 0; j < n; ++j) {
      const long jj = static_cast<long>(j) - lag;
      if (jj < 0 || jj >= static_cast<long>(n) || !valid[j]) continue;
      ma += a[j]; mx += x[static_cast<std::size_t>(jj)]; c += 1;
    }
    if (c < 10) return 0.0;
    ma /= c; mx /= c;
    double sab = 0, saa = 0, sxx = 0;
    for (std::size_t j = 0; j < n; ++j) {
      const long jj = static_cast<long>(j) - lag;
      if (jj < 0 || jj >= static_cast<long>(n) || !valid[j]) continue;
      const double da = a[j] - ma, dx = x[static_cast<std::size_t>(jj)] - mx;
      sab += da * dx; saa += da * da; sxx += dx * dx;
    }
    return saa > 0 && sxx > 0 ? sab / std::sqrt(saa * sxx) : 0.0;
  };
  o.corr_V = corr(r, v, 0);
  o.corr_dVdt = corr(r, vd, 0);
  const long maxlag = static_cast<long>(std::lround(0.2 / dt));
  for (long lag = -maxlag; lag <= maxlag; lag += std::max<long>(1, maxlag / 20)) {
    const double cv = corr(r, v, lag), cd = corr(r, vd, lag);
    if (std::abs(cv) > std::abs(o.corr_V_max)) { o.corr_V_max = cv; o.lag_V_s = lag * dt; }
    if (std::abs(cd) > std::abs(o.corr_dVdt_max)) { o.corr_dVdt_max = cd; o.lag_dVdt_s = lag * dt; }
  }
  if (!ri.empty()) {
    std::vector<std::uint8_t> all(n, 1);
    std::vector<double> rim(ri);
    const double m = std::accumulate(ri.begin(), ri.end(), 0.0) / static_cast<double>(n);
    for (double& x : rim) x -= m;
    double sab = 0, saa = 0, sxx = 0, mv = std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(n);
    for (std::size_t j = 0; j < n; ++j) {
      sab += rim[j] * (v[j] - mv); saa += rim[j] * rim[j]; sxx += (v[j] - mv) * (v[j] - mv);
    }
    o.corr_i_V = saa > 0 && sxx > 0 ? sab / std::sqrt(saa * sxx) : 0.0;
  }
  // Drift during holds: least-squares slope of the residual over each hold (> 0.5 s; the first
  // 0.2 s after the edge left out).
  double sum_abs = 0, sum_sig = 0;
  int holds = 0;
  for (std::size_t a = 0; a < n;) {
    std::size_t b = a;
    while (b < n && regime[b] == regime[a]) ++b;
    const bool hold = regime[a] == 3 || regime[a] == 4;
    const std::size_t skip = static_cast<std::size_t>(std::lround(0.2 / dt));
    if (hold && (b - a) * dt > 0.5 && b - a > skip + 10) {
      double st = 0, sr = 0, stt = 0, str = 0, c = 0;
      for (std::size_t j = a + skip; j < b; ++j) {
        if (!valid[j]) continue;
        st += t[j]; sr += rq[j]; stt += t[j] * t[j]; str += t[j] * rq[j]; c += 1;
      }
      const double den = c * stt - st * st;
      if (c > 10 && den > 0) {
        const double slope = (c * str - st * sr) / den;
        sum_abs += std::abs(slope);
        sum_sig += std::abs(slope) * (b - a - skip) * dt / std::max(sigma_q, 1e-300);
        ++holds;
      }
    }
    a = b;
  }
  if (holds > 0) {
    o.hold_drift_m_per_s = sum_abs / holds;
    o.hold_drift_sigma = sum_sig / holds;
  }
  // Loop area of residual vs V.
  double area = 0, rmin = INFINITY, rmax = -INFINITY, vmin = INFINITY, vmax = -INFINITY;
  for (std::size_t j = 1; j + 1 < n; ++j) {
    area += rq[j] * (v[j + 1] - v[j - 1]) / 2;
    rmin = std::min(rmin, rq[j]); rmax = std::max(rmax, rq[j]);
    vmin = std::min(vmin, v[j]); vmax = std::max(vmax, v[j]);
  }
  const double box = (rmax - rmin) * (vmax - vmin);
  o.loop_area = box > 0 ? area / box : 0.0;
  return o;
}

Diagnosis diagnose(const model::ModelFile& nominal, const std::vector<PreparedExperiment>& fit,
                   const std::vector<PreparedExperiment>& holdout, const DiagnoseOptions& opt) {
  const auto t0 = Clock::now();
  auto say = [&](const std::string& s) {
    if (opt.progress) {
      char buf[32];
      std::snprintf(buf, sizeof buf, "[%7.2f s] ", seconds_since(t0));
      opt.progress(buf + s);
    }
  };
  if (fit.empty()) throw std::invalid_argument("diagnose: no experiment to fit");
  Problem P;
  P.base_p = nominal.params;
  P.base_e = effects_from_json(nominal.effects);
  P.use_current = opt.use_current;
  P.integ = opt.integrator;
  auto make = [&](const PreparedExperiment& e) {
    Data d{&e, corrected_current(e), std::max(e.sigma_q_m, 1e-12), 0};
    d.si = std::max(identify::noise_sigma(d.i), 1e-15);
    return d;
  };
  for (const auto& e : fit) P.fit.push_back(make(e));
  for (const auto& e : holdout) P.hold.push_back(make(e));
  Diagnosis D;
  std::vector<Effect> cands = opt.candidates;
  if (cands.empty())
    for (const auto& c : catalogue()) cands.push_back(c.effect);

  // Free parameters of the nominal refit.
  std::vector<FreeP> nominal_fp;
  {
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
      nominal_fp.push_back(f);
    }
  }
  auto z_of = [&](const std::vector<FreeP>& fp, const model::ModelParams& p, const EffectParams& e) {
    std::vector<double> z;
    for (const auto& f : fp)
      z.push_back((f.nominal ? identify::param_ref(p, f.nid) : e[f.eid]) / f.scale);
    return z;
  };

  // Baseline (nominal, possibly refitted).
  say("baseline: simulating the nominal model on " + std::to_string(fit.size()) + " fit + " +
      std::to_string(holdout.size()) + " held-out experiments");
  P.fp = nominal_fp;
  FitOut base = run_fit(P, {z_of(P.fp, P.base_p, P.base_e)}, opt, "nominal refit");
  {
    model::ModelParamsT<double> p;
    EffectParams e;
    apply(P, base.z.data(), p, e);
    P.base_p = p;
  }
  const model::ModelParams baseline_params = P.base_p;
  D.n_fit = base.fit.n();
  D.n_holdout = base.hold.n();
  const double lnn = std::log(std::max<double>(2.0, static_cast<double>(D.n_fit)));
  D.baseline_chi2_fit = base.fit.total();
  D.baseline_chi2_holdout = base.hold.total();
  D.baseline_score = base.fit.total() + static_cast<double>(nominal_fp.size()) * lnn + base.hold.total();
  {
    char b[200];
    std::snprintf(b, sizeof b, "baseline chi2/n: fit %.4g (n %zu), held-out %.4g (n %zu)",
                  base.fit.total() / std::max<std::size_t>(1, base.fit.n()), base.fit.n(),
                  base.hold.n() ? base.hold.total() / base.hold.n() : 0.0, base.hold.n());
    say(b);
  }

  // Locate: regimes and residual tests per experiment (nominal residuals).
  auto analyse = [&](const Data& d, bool is_hold, const std::vector<FreeP>& fp, const std::vector<double>& z,
                     bool nominal_pass, ExperimentReport& R) {
    Problem Q = P;
    Q.fp = fp;
    const auto tr = simulate<double>(Q, d, z.data());
    const auto& e = *d.e;
    if (nominal_pass) {
      R.source = e.source;
      R.holdout = is_hold;
      R.sigma_q = d.sq;
      R.sigma_i = d.si;
      R.t = e.t; R.v = e.v; R.q = e.q; R.i = d.i; R.q_valid = e.q_valid;
      R.q_nom = tr.q; R.i_nom = tr.i;
      R.nominal = channel_fit(d, tr, P.use_current);
      const auto reg = segment_regimes(e.t, e.v);
      std::vector<double> rq(e.size()), ri(e.size());
      for (std::size_t j = 0; j < e.size(); ++j) { rq[j] = e.q[j] - tr.q[j]; ri[j] = d.i[j] - tr.i[j]; }
      R.tests = residual_tests(e.t, e.v, rq, P.use_current ? ri : std::vector<double>{}, e.q_valid, d.sq, reg);
      for (int g = 0; g < 5; ++g) {
        RegimeStats s;
        s.regime = regime_name(g);
        double sq2 = 0, si2 = 0, mq = 0, mi = 0;
        for (std::size_t j = 0; j < e.size(); ++j) {
          if (reg[j] != g || !e.q_valid[j]) continue;
          ++s.n; sq2 += rq[j] * rq[j]; mq += rq[j]; si2 += ri[j] * ri[j]; mi += ri[j];
        }
        if (s.n == 0) continue;
        const double nn = static_cast<double>(s.n);
        s.rms_q = std::sqrt(sq2 / nn); s.mean_q = mq / nn; s.rms_i = std::sqrt(si2 / nn); s.mean_i = mi / nn;
        s.rms_q_sigma = s.rms_q / d.sq; s.rms_i_sigma = s.rms_i / d.si;
        R.regimes.push_back(s);
      }
      const double chi2 = R.nominal.chi2_q + R.nominal.chi2_i;
      R.consistent_with_noise = noise_consistent(chi2, R.nominal.n_q + R.nominal.n_i, opt) &&
                                R.tests.ljung_box_z < opt.ljung_box_z;
    } else {
      R.q_aug = tr.q; R.i_aug = tr.i;
      R.augmented = channel_fit(d, tr, P.use_current);
    }
  };
  for (const auto& d : P.fit) { D.experiments.emplace_back(); analyse(d, false, nominal_fp, base.z, true, D.experiments.back()); }
  for (const auto& d : P.hold) { D.experiments.emplace_back(); analyse(d, true, nominal_fp, base.z, true, D.experiments.back()); }
  for (const auto& R : D.experiments) {
    char b[400];
    std::snprintf(b, sizeof b, "  %s%s: fit q %.2f %% (ceiling %.2f), i %.2f %% (ceiling %.2f); Ljung-Box z %.1f, "
                  "corr(r,V) %.2f, corr(r,dV/dt) %.2f, hold drift %.2g m/s, loop %.3f%s",
                  R.source.c_str(), R.holdout ? " [held out]" : "", R.nominal.fit_q, R.nominal.ceiling_q,
                  R.nominal.fit_i, R.nominal.ceiling_i, R.tests.ljung_box_z, R.tests.corr_V, R.tests.corr_dVdt,
                  R.tests.hold_drift_m_per_s, R.tests.loop_area, R.consistent_with_noise ? "  (noise)" : "");
    say(b);
  }

  // Name: rounds of candidate fits.
  const double chi2_tot0 = base.fit.total() + base.hold.total();
  const double n_tot = static_cast<double>(base.fit.n() + base.hold.n());
  bool consistent = noise_consistent(chi2_tot0, base.fit.n() + base.hold.n(), opt);
  for (const auto& R : D.experiments) consistent = consistent && R.tests.ljung_box_z < opt.ljung_box_z;
  std::vector<FreeP> cur_fp = nominal_fp;
  std::vector<double> cur_z = base.z;
  EffectParams cur_e = P.base_e;
  double cur_score = D.baseline_score, cur_chi2 = chi2_tot0;
  std::vector<Effect> named;
  std::string stop_reason;
  if (consistent) {
    D.verdict = "no_discrepancy";
    say("residuals are consistent with the noise: no discrepancy");
  }
  for (int round = 1; round <= opt.max_rounds && !consistent; ++round) {
    say("round " + std::to_string(round) + ": fitting " + std::to_string(cands.size() - named.size()) + " candidates");
    std::vector<CandidateResult> results;
    for (Effect c : cands) {
      if (cur_e.on(c)) continue;
      const auto tc = Clock::now();
      const auto& info = effect_info(c);
      Problem Q = P;
      Q.base_e = cur_e;
      Q.base_e.enable(c);
      Q.fp = cur_fp;
      for (const auto& pi : info.params) {
        FreeP f;
        f.eid = pi.id; f.lo = pi.lower; f.hi = pi.upper; f.scale = pi.scale; f.name = info.name + "." + pi.name;
        Q.fp.push_back(f);
      }
      // Starts: the current estimate for everything already free, the grid for the new effect.
      std::vector<std::vector<double>> starts{cur_z};
      for (const auto& pi : info.params) {
        std::vector<std::vector<double>> next;
        for (const auto& s : starts)
          for (double v0 : pi.starts) { auto z = s; z.push_back(v0 / pi.scale); next.push_back(z); }
        starts = next;
      }
      const FitOut fo = run_fit(Q, starts, opt, info.name);
      CandidateResult cr;
      cr.effect = info.name;
      cr.round = round;
      cr.k = static_cast<int>(Q.fp.size());
      cr.chi2_fit = fo.fit.total();
      cr.chi2_holdout = fo.hold.total();
      cr.aic = cr.chi2_fit + 2.0 * cr.k;
      cr.bic = cr.chi2_fit + cr.k * lnn;
      cr.score = cr.bic + cr.chi2_holdout;
      cr.delta_score = cur_score - cr.score;
      cr.explained = (cur_chi2 - (cr.chi2_fit + cr.chi2_holdout)) / std::max(cur_chi2 - n_tot, 1e-9);
      model::ModelParamsT<double> p;
      apply(Q, fo.z.data(), p, cr.fitted);
      cr.nominal_params = p;
      for (std::size_t k = 0; k < Q.fp.size(); ++k)
        cr.params.push_back({Q.fp[k].name, fo.z[k] * Q.fp[k].scale, fo.sigma[k], 0});
      cr.seconds = seconds_since(tc);
      char b[300];
      std::snprintf(b, sizeof b, "  %-20s chi2 fit %.6g, held-out %.6g, BIC %.6g, score gain %.4g, explains %.1f %% (%.1f s)",
                    info.name.c_str(), cr.chi2_fit, cr.chi2_holdout, cr.bic, cr.delta_score,
                    100 * cr.explained, cr.seconds);
      say(b);
      results.push_back(cr);
    }
    if (results.empty()) break;
    std::sort(results.begin(), results.end(), [](const auto& a, const auto& b) { return a.score < b.score; });
    const auto& c1 = results[0];
    const bool decisive = c1.delta_score > opt.decisive;
    // Clear margin: the runner-up is worse by the absolute margin and by 10 % of what the best
    // candidate still leaves unexplained (its excess chi-square over the noise).
    const double c1_excess = std::max(0.0, c1.chi2_fit + c1.chi2_holdout - n_tot);
    const bool margin_ok = results.size() < 2 ||
                           results[1].score - c1.score > std::max(opt.margin, 0.1 * c1_excess);
    for (auto& r : results) D.candidates.push_back(r);
    const double total_explained = (chi2_tot0 - (c1.chi2_fit + c1.chi2_holdout)) / std::max(chi2_tot0 - n_tot, 1e-9);
    const bool can_continue = round < opt.max_rounds;
    if (decisive && margin_ok && (c1.explained >= opt.explained || (can_continue && c1.explained >= 0.3))) {
      const Effect e = parse_effect(c1.effect);
      named.push_back(e);
      cur_e = c1.fitted;
      P.base_p = c1.nominal_params;
      // The new effect's parameters stay free in later rounds.
      for (const auto& pi : effect_info(e).params) {
        FreeP f;
        f.eid = pi.id; f.lo = pi.lower; f.hi = pi.upper; f.scale = pi.scale; f.name = effect_name(e) + "." + pi.name;
        cur_fp.push_back(f);
      }
      cur_z = z_of(cur_fp, P.base_p, cur_e);
      cur_score = c1.score;
      cur_chi2 = c1.chi2_fit + c1.chi2_holdout;
      D.effect_sigma = EffectParams{};
      for (const auto& pv : c1.params)
        for (const auto& f : cur_fp)
          if (!f.nominal && f.name == pv.name) D.effect_sigma[f.eid] = pv.sigma;
      say("  -> " + c1.effect + " (score gain " + std::to_string(c1.delta_score) + ", margin " +
          (results.size() > 1 ? std::to_string(results[1].score - c1.score) : std::string("-")) + ")");
      consistent = noise_consistent(cur_chi2, base.fit.n() + base.hold.n(), opt);
      if (total_explained >= opt.explained && consistent) break;
      continue;
    }
    if (decisive && !margin_ok && c1.explained >= opt.explained && named.empty()) {
      D.verdict = "ambiguous";
      D.top = {c1.effect, results[1].effect};
      D.suggestion = discriminating_experiment(parse_effect(c1.effect), parse_effect(results[1].effect));
    }
    stop_reason = decisive ? (margin_ok ? "best candidate explains too little" : "no clear margin")
                           : "no candidate gives decisive evidence";
    break;
  }
  const double final_explained = (chi2_tot0 - cur_chi2) / std::max(chi2_tot0 - n_tot, 1e-9);
  if (D.verdict.empty()) {
    if (!named.empty() && final_explained >= opt.explained) {
      D.verdict = "named";
    } else {
      D.verdict = "unexplained";
      if (!named.empty()) {
        D.notes.push_back("partially explained (" + std::to_string(100 * final_explained) + " % of the excess chi2) by:");
        for (auto e : named) D.notes.push_back("  " + effect_name(e));
        named.clear();
        cur_e = effects_from_json(nominal.effects);
        P.base_p = baseline_params;
        D.effect_sigma = EffectParams{};
      }
      // Where it sits: the worst regime of the worst experiment.
      double worst = 0;
      std::string where;
      for (const auto& R : D.experiments)
        for (const auto& s : R.regimes)
          if (s.rms_q_sigma > worst) { worst = s.rms_q_sigma; where = R.source + ", regime " + s.regime; }
      D.suggestion = "largest q residual: " + where + " (" + std::to_string(worst) + " sigma rms)" +
                     (stop_reason.empty() ? "" : "; " + stop_reason);
    }
  }
  for (auto e : named) D.effects.push_back(effect_name(e));
  D.effect_params = cur_e;
  D.nominal_params = P.base_p;
  // Show: augmented predictions.
  {
    P.base_e = cur_e;
    std::size_t k = 0;
    for (const auto& d : P.fit) analyse(d, false, {}, {}, false, D.experiments[k++]);
    for (const auto& d : P.hold) analyse(d, true, {}, {}, false, D.experiments[k++]);
  }
  D.seconds = seconds_since(t0);
  say("verdict: " + D.verdict + (D.effects.empty() ? "" : " (" + D.effects.front() + (D.effects.size() > 1 ? " + " + D.effects[1] : "") + ")"));
  return D;
}

}  // namespace hasel::discrepancy
