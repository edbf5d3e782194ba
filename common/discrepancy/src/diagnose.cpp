#include "hasel/discrepancy/diagnose.hpp"
#include "hasel/discrepancy/fit_rate.hpp"

#include <ceres/ceres.h>

#include <Eigen/Dense>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <numeric>
#include <random>
#include <mutex>
#include <sstream>
#include <thread>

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

/// One experiment at its fit rate (fit_rate.hpp).
struct Data {
  FitRecord r;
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
  return simulate_record<T>(p, e, d.r.mass_kg, d.r.t, d.r.v, d.r.dt_s, d.r.curvature_weight, P.integ,
                            d.r.factor > 1, d.r.loads);
}

template <typename T>
bool residuals(const Problem& P, const Data& d, const T* z, T* r) {
  const auto tr = simulate(P, d, z);
  const auto& R = d.r;
  const std::size_t n = R.size();
  for (std::size_t j = 0; j < n; ++j) {
    r[j] = R.q_valid[j] ? (tr.q[j] - T(R.q[j])) / T(R.sigma_q) : T(0);
    if (P.use_current) r[n + j] = R.i_valid[j] ? (tr.i[j] - T(R.i[j])) / T(R.sigma_i) : T(0);
  }
  for (std::size_t j = 0; j < (P.use_current ? 2 : 1) * n; ++j)
    if (!std::isfinite(identify::detail::value_of(r[j]))) return false;
  return true;
}

class ExpCost : public ceres::CostFunction {
 public:
  ExpCost(const Problem& P, const Data& d) : P_(P), d_(d) {
    set_num_residuals(static_cast<int>((P.use_current ? 2 : 1) * d.r.size()));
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
    const auto& R = d.r;
    for (std::size_t j = 0; j < R.size(); ++j) {
      if (R.q_valid[j]) {
        const double r = (tr.q[j] - R.q[j]) / R.sigma_q;
        c.q += r * r;
        ++c.nq;
      }
      if (P.use_current && R.i_valid[j]) {
        const double r = (tr.i[j] - R.i[j]) / R.sigma_i;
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
  double cost = INFINITY;        // 2 x Ceres cost on the fit data (chi2)
  int iterations = 0;
};

/// Chi-square of every start (one double simulation each), best first.
std::vector<std::pair<double, std::size_t>> screen_starts(const Problem& P,
                                                          const std::vector<std::vector<double>>& starts) {
  std::vector<std::pair<double, std::size_t>> screened;
  for (std::size_t s = 0; s < starts.size(); ++s)
    screened.push_back({chi2_of(P, P.fit, starts[s].data()).total(), s});
  std::sort(screened.begin(), screened.end());
  return screened;
}

/// Bounded Levenberg-Marquardt from z (in place); returns chi2 at the end.
double optimise(const Problem& P, std::vector<double>& z, int max_iterations, int threads, int* iterations) {
  const int nf = static_cast<int>(P.fp.size());
  if (nf == 0 || max_iterations <= 0) return chi2_of(P, P.fit, z.data()).total();
  ceres::Problem prob;
  for (const auto& d : P.fit) prob.AddResidualBlock(new ExpCost(P, d), nullptr, z.data());
  for (int k = 0; k < nf; ++k) {
    if (std::isfinite(P.fp[k].lo)) prob.SetParameterLowerBound(z.data(), k, P.fp[k].lo / P.fp[k].scale);
    if (std::isfinite(P.fp[k].hi)) prob.SetParameterUpperBound(z.data(), k, P.fp[k].hi / P.fp[k].scale);
  }
  ceres::Solver::Options so;
  so.max_num_iterations = max_iterations;
  so.num_threads = std::max(1, threads);
  so.linear_solver_type = ceres::DENSE_QR;
  so.function_tolerance = 1e-8;
  so.parameter_tolerance = 1e-9;
  // No projected line search after each bounded step: it evaluates Jacobians (a full Jet
  // simulation per trial) for little gain; the bounds are enforced by projection anyway.
  so.max_num_line_search_step_size_iterations = 0;
  ceres::Solver::Summary sum;
  ceres::Solve(so, &prob, &sum);
  if (iterations) *iterations += static_cast<int>(sum.iterations.size());
  return 2 * sum.final_cost;
}

/// Chi-square on fit and held-out data and the standard errors at z:
/// (J^T J)^-1 scaled by max(1, chi2_red), from the exact Jacobian.
FitOut finish(const Problem& P, const std::vector<double>& z) {
  const int nf = static_cast<int>(P.fp.size());
  FitOut best;
  best.z = z;
  best.fit = chi2_of(P, P.fit, best.z.data());
  best.hold = chi2_of(P, P.hold, best.z.data());
  best.cost = best.fit.total();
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

/// Screen the starts, optimise the best `opt.optimise_starts`, finish.
FitOut run_fit(const Problem& P, const std::vector<std::vector<double>>& starts, const DiagnoseOptions& opt) {
  const auto screened = screen_starts(P, starts);
  std::vector<double> best_z = starts[screened.front().second];
  double best = INFINITY;
  int its = 0;
  const int nopt = std::min<int>(std::max(1, opt.optimise_starts), static_cast<int>(screened.size()));
  for (int s = 0; s < nopt && !P.fp.empty(); ++s) {
    std::vector<double> z = starts[screened[static_cast<std::size_t>(s)].second];
    const double c = optimise(P, z, opt.max_iterations, opt.num_threads, &its);
    if (c < best) { best = c; best_z = z; }
  }
  FitOut o = finish(P, best_z);
  o.iterations = its;
  return o;
}

/// Runs fn(k) for k in [0, n) on `threads` threads (in order of k on each).
void parallel_for(std::size_t n, int threads, const std::function<void(std::size_t)>& fn) {
  const int nt = std::max(1, std::min<int>(threads, static_cast<int>(n)));
  if (nt <= 1) {
    for (std::size_t k = 0; k < n; ++k) fn(k);
    return;
  }
  std::mutex m;
  std::size_t next = 0;
  std::exception_ptr err;
  auto worker = [&] {
    for (;;) {
      std::size_t k;
      {
        std::lock_guard<std::mutex> l(m);
        if (next >= n || err) return;
        k = next++;
      }
      try {
        fn(k);
      } catch (...) {
        std::lock_guard<std::mutex> l(m);
        if (!err) err = std::current_exception();
      }
    }
  };
  std::vector<std::thread> pool;
  for (int t = 0; t < nt; ++t) pool.emplace_back(worker);
  for (auto& t : pool) t.join();
  if (err) std::rethrow_exception(err);
}

ChannelFit channel_fit(const Data& d, const AugTrajectory<double>& tr, bool use_current) {
  ChannelFit f;
  const auto& e = d.r;
  f.fit_q = identify::fit_percent(e.q, tr.q, &e.q_valid);
  f.fit_i = identify::fit_percent(e.i, tr.i, &e.i_valid);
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

bool noise_consistent(double chi2, std::size_t n, const DiagnoseOptions& opt) {
  if (n == 0) return true;
  const double red = chi2 / static_cast<double>(n);
  return red <= 1.0 + std::max(opt.noise_tolerance, 5.0 * std::sqrt(2.0 / static_cast<double>(n)));
}

constexpr int kNumRegimes = 6;
const char* regime_name(int r) {
  static const char* k[kNumRegimes] = {"rest", "rising", "falling", "holding", "zero_after", "load_change"};
  return k[r];
}

}  // namespace

std::vector<int> segment_regimes(const std::vector<double>& t, const std::vector<double>& v,
                                 const std::vector<LoadEvent>& loads, double load_window_s) {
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
  for (const auto& l : loads)
    for (std::size_t j = 0; j < n; ++j)
      if (t[j] >= l.t_s && t[j] < l.t_s + load_window_s) reg[j] = 5;
  return reg;
}

std::vector<int> frequency_bands(const std::vector<double>& t, const std::vector<double>& v,
                                 double split_Hz, double window_s) {
  const std::size_t n = v.size();
  std::vector<int> band(n, 0);
  if (n < 5) return band;
  const double dt = (t.back() - t.front()) / static_cast<double>(n - 1);
  double vmax = 0;
  for (double x : v) vmax = std::max(vmax, std::abs(x));
  if (!(vmax > 0)) return band;
  // Prefix sums of V, V^2 and (dV/dt)^2 (central differences) for O(1) windows.
  std::vector<double> s1(n + 1, 0.0), s2(n + 1, 0.0), sd(n + 1, 0.0);
  for (std::size_t j = 0; j < n; ++j) {
    const std::size_t a = j == 0 ? 0 : j - 1, b = j + 1 < n ? j + 1 : n - 1;
    const double vd = (v[b] - v[a]) / ((b - a) * dt);
    s1[j + 1] = s1[j] + v[j];
    s2[j + 1] = s2[j] + v[j] * v[j];
    sd[j + 1] = sd[j] + vd * vd;
  }
  const auto hw = static_cast<std::size_t>(std::max(2L, std::lround(0.5 * window_s / dt)));
  for (std::size_t j = 0; j < n; ++j) {
    const std::size_t a = j > hw ? j - hw : 0, b = std::min(n, j + hw + 1);
    const double c = static_cast<double>(b - a);
    const double mean = (s1[b] - s1[a]) / c;
    const double var = std::max(0.0, (s2[b] - s2[a]) / c - mean * mean);
    if (std::sqrt(var) < 0.02 * vmax) continue;
    const double f = std::sqrt((sd[b] - sd[a]) / c / var) / (2 * M_PI);
    band[j] = f < split_Hz ? 1 : 2;
  }
  return band;
}

std::vector<LoadEvent> load_events(const io::Experiment& e) {
  std::vector<LoadEvent> out;
  if (e.has("load_mass_kg") && e.has("t_s")) {
    const auto& m = e.column("load_mass_kg");
    const auto& t = e.column("t_s");
    for (std::size_t j = 1; j < m.size(); ++j)
      if (std::isfinite(m[j]) && std::isfinite(m[j - 1]) &&
          std::abs(m[j] - m[j - 1]) > 1e-9 * std::max(1.0, std::abs(m[j - 1])))
        out.push_back({t[j], m[j]});
    return out;
  }
  if (e.meta.contains("load_changes") && e.meta["load_changes"].is_array())
    for (const auto& l : e.meta["load_changes"])
      out.push_back({l.at("t_s").get<double>(), l.at("load_mass_kg").get<double>()});
  return out;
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
  double Q = 0, rho2 = 0;
  for (int k = 1; k <= L && static_cast<std::size_t>(k) < n; ++k) {
    double ck = 0;
    for (std::size_t j = static_cast<std::size_t>(k); j < n; ++j) ck += r[j] * r[j - static_cast<std::size_t>(k)];
    const double rho = c0 > 0 ? ck / c0 : 0;
    Q += rho * rho / static_cast<double>(n - static_cast<std::size_t>(k));
    rho2 += rho * rho;
  }
  o.ljung_box_rho_rms = std::sqrt(rho2 / L);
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
  double sum_abs = 0, sum_sig = 0, sum_z2 = 0;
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
        // Standard deviation of the slope for white noise: sigma / sqrt(sum (t - mean t)^2).
        const double z = slope * std::sqrt(den / c) / std::max(sigma_q, 1e-300);
        sum_z2 += z * z;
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
    o.hold_drift_z = (sum_z2 - holds) / std::sqrt(2.0 * holds);
  }
  // Loop area of residual vs V: closed integral of r dV (trapezoid), normalised by the bounding
  // box, and in units of its standard deviation for white noise, sigma sqrt(sum dV_j^2).
  double area = 0, dv2 = 0, rmin = INFINITY, rmax = -INFINITY, vmin = INFINITY, vmax = -INFINITY;
  for (std::size_t j = 1; j + 1 < n; ++j) {
    if (!valid[j]) continue;
    const double dv = (v[j + 1] - v[j - 1]) / 2;
    area += r[j] * dv;
    dv2 += dv * dv;
    rmin = std::min(rmin, rq[j]); rmax = std::max(rmax, rq[j]);
    vmin = std::min(vmin, v[j]); vmax = std::max(vmax, v[j]);
  }
  const double box = (rmax - rmin) * (vmax - vmin);
  o.loop_area = box > 0 ? area / box : 0.0;
  o.loop_area_z = dv2 > 0 ? std::abs(area) / (std::max(sigma_q, 1e-300) * std::sqrt(dv2)) : 0.0;
  // Correlations in sigmas of their null distribution (white residual: sd 1/sqrt(n)).
  o.corr_V_z = std::abs(o.corr_V_max) * std::sqrt(std::max(1.0, cnt));
  o.corr_dVdt_z = std::abs(o.corr_dVdt_max) * std::sqrt(std::max(1.0, cnt));
  return o;
}

Diagnosis diagnose(const model::ModelFile& nominal, const std::vector<PreparedExperiment>& fit,
                   const std::vector<PreparedExperiment>& holdout, const DiagnoseOptions& opt) {
  const auto t0 = Clock::now();
  std::mutex say_mutex;
  auto say = [&](const std::string& s) {
    if (opt.progress) {
      char buf[32];
      std::snprintf(buf, sizeof buf, "[%7.2f s] ", seconds_since(t0));
      std::lock_guard<std::mutex> l(say_mutex);
      opt.progress(buf + s);
    }
  };
  if (fit.empty()) throw std::invalid_argument("diagnose: no experiment to fit");
  Problem P;
  P.base_p = nominal.params;
  P.base_e = effects_from_json(nominal.effects);
  P.use_current = opt.use_current;
  P.integ = opt.integrator;
  // The fit records: each experiment at the rate chosen (and validated) for it.
  {
    std::vector<const PreparedExperiment*> all;
    for (const auto& e : fit) all.push_back(&e);
    for (const auto& e : holdout) all.push_back(&e);
    std::vector<Data> recs(all.size());
    std::vector<std::string> logs(all.size());
    parallel_for(all.size(), opt.num_threads, [&](std::size_t k) {
      const auto& e = *all[k];
      const auto i = corrected_current(e);
      const auto le = opt.load_events.find(e.source);
      recs[k].r = make_fit_record(e, i, identify::noise_sigma(i), P.base_p, P.base_e, P.integ,
                                  P.use_current, opt.fit_rate, &logs[k],
                                  le == opt.load_events.end() ? std::vector<LoadEvent>{} : le->second);
    });
    for (std::size_t k = 0; k < all.size(); ++k) {
      say(logs[k]);
      (k < fit.size() ? P.fit : P.hold).push_back(std::move(recs[k]));
    }
  }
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
  FitOut base = run_fit(P, {z_of(P.fp, P.base_p, P.base_e)}, opt);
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
    const auto& e = d.r;
    if (nominal_pass) {
      R.source = e.source;
      R.holdout = is_hold;
      R.sigma_q = e.sigma_q;
      R.sigma_i = e.sigma_i;
      R.native_rate_Hz = e.native_rate_Hz;
      R.fit_rate_Hz = 1.0 / e.dt_s;
      R.masked_fraction = e.masked_fraction;
      R.t = e.t; R.v = e.v; R.q = e.q; R.i = e.i; R.q_valid = e.q_valid;
      R.q_nom = tr.q; R.i_nom = tr.i;
      R.nominal = channel_fit(d, tr, P.use_current);
      const auto le = opt.load_events.find(e.source);
      const std::vector<LoadEvent> loads = le == opt.load_events.end() ? std::vector<LoadEvent>{} : le->second;
      const auto reg = segment_regimes(e.t, e.v, loads);
      std::vector<double> rq(e.size()), ri(e.size());
      for (std::size_t j = 0; j < e.size(); ++j) {
        rq[j] = e.q[j] - tr.q[j];
        ri[j] = e.i_valid[j] ? e.i[j] - tr.i[j] : 0.0;
      }
      R.tests = residual_tests(e.t, e.v, rq, P.use_current ? ri : std::vector<double>{}, e.q_valid, e.sigma_q, reg);
      // Residual statistics over the samples of one regime or band.
      auto add_stats = [&](const std::string& name, const std::vector<int>& label, int g) {
        RegimeStats s;
        s.regime = name;
        double sq2 = 0, si2 = 0, mq = 0, mi = 0;
        for (std::size_t j = 0; j < e.size(); ++j) {
          if (label[j] != g || !e.q_valid[j]) continue;
          ++s.n; sq2 += rq[j] * rq[j]; mq += rq[j]; si2 += ri[j] * ri[j]; mi += ri[j];
        }
        if (s.n == 0) return;
        const double nn = static_cast<double>(s.n);
        s.rms_q = std::sqrt(sq2 / nn); s.mean_q = mq / nn; s.rms_i = std::sqrt(si2 / nn); s.mean_i = mi / nn;
        s.rms_q_sigma = s.rms_q / e.sigma_q; s.rms_i_sigma = s.rms_i / e.sigma_i;
        R.regimes.push_back(s);
      };
      for (int g = 0; g < kNumRegimes; ++g) add_stats(regime_name(g), reg, g);
      // Frequency bands (overlapping the regimes above).
      const auto bands = frequency_bands(e.t, e.v);
      add_stats("low_frequency", bands, 1);
      add_stats("high_frequency", bands, 2);
      // Constant-load intervals.
      if (!loads.empty()) {
        std::vector<double> edges{e.t.front()};
        std::vector<double> masses{e.mass_kg};
        for (const auto& l : loads) { edges.push_back(l.t_s); masses.push_back(l.mass_kg); }
        edges.push_back(e.t.back() + e.dt_s);
        for (std::size_t s = 0; s + 1 < edges.size(); ++s) {
          LoadSegment seg;
          seg.t_begin_s = edges[s]; seg.t_end_s = edges[s + 1]; seg.mass_kg = masses[s];
          double s2 = 0, m1 = 0;
          for (std::size_t j = 0; j < e.size(); ++j)
            if (e.q_valid[j] && e.t[j] >= seg.t_begin_s && e.t[j] < seg.t_end_s) { ++seg.n; s2 += rq[j] * rq[j]; m1 += rq[j]; }
          if (seg.n > 0) {
            seg.rms_q = std::sqrt(s2 / seg.n); seg.mean_q = m1 / seg.n; seg.rms_q_sigma = seg.rms_q / e.sigma_q;
          }
          R.load_segments.push_back(seg);
        }
      }
      const double chi2 = R.nominal.chi2_q + R.nominal.chi2_i;
      const auto& T = R.tests;
      if (!noise_consistent(chi2, R.nominal.n_q + R.nominal.n_i, opt)) R.noise_failures.push_back("chi2");
      if (!(T.ljung_box_z < opt.ljung_box_z) && !(T.ljung_box_rho_rms < opt.ljung_box_min_rho))
        R.noise_failures.push_back("ljung_box");
      if (T.corr_V_z > opt.corr_z && std::abs(T.corr_V_max) > opt.corr_min) R.noise_failures.push_back("corr_V");
      if (T.corr_dVdt_z > opt.corr_z && std::abs(T.corr_dVdt_max) > opt.corr_min) R.noise_failures.push_back("corr_dVdt");
      if (T.hold_drift_z > opt.drift_z && T.hold_drift_sigma > opt.drift_min_sigma) R.noise_failures.push_back("hold_drift");
      if (T.loop_area_z > opt.loop_z && std::abs(T.loop_area) > opt.loop_min) R.noise_failures.push_back("loop_area");
      R.consistent_with_noise = R.noise_failures.empty();
    } else {
      R.q_aug = tr.q; R.i_aug = tr.i;
      R.augmented = channel_fit(d, tr, P.use_current);
    }
  };
  {
    std::vector<std::pair<const Data*, bool>> all;
    for (const auto& d : P.fit) all.push_back({&d, false});
    for (const auto& d : P.hold) all.push_back({&d, true});
    D.experiments.resize(all.size());
    parallel_for(all.size(), opt.num_threads, [&](std::size_t k) {
      analyse(*all[k].first, all[k].second, nominal_fp, base.z, true, D.experiments[k]);
    });
  }
  for (const auto& R : D.experiments) {
    char b[600];
    std::string fails;
    for (const auto& f : R.noise_failures) fails += (fails.empty() ? "" : ",") + f;
    std::snprintf(b, sizeof b, "  %s%s: fit q %.2f %% (ceiling %.2f), i %.2f %% (ceiling %.2f); Ljung-Box z %.1f, "
                  "corr(r,V) %.2f, corr(r,dV/dt) %.2f, hold drift %.2g m/s (z %.1f), loop %.3f (z %.1f)  %s%s",
                  R.source.c_str(), R.holdout ? " [held out]" : "", R.nominal.fit_q, R.nominal.ceiling_q,
                  R.nominal.fit_i, R.nominal.ceiling_i, R.tests.ljung_box_z, R.tests.corr_V_max, R.tests.corr_dVdt_max,
                  R.tests.hold_drift_m_per_s, R.tests.hold_drift_z, R.tests.loop_area, R.tests.loop_area_z,
                  R.consistent_with_noise ? "(consistent with noise)" : "not noise: ", fails.c_str());
    say(b);
  }

  // Name: rounds of candidate fits.
  const double chi2_tot0 = base.fit.total() + base.hold.total();
  const double n_tot = static_cast<double>(base.fit.n() + base.hold.n());
  // The excess chi-square a candidate must explain is never taken below its own noise
  // fluctuation sqrt(2 n): below that there is nothing to explain, and a decisive but small
  // gain (an effect fitting a sampling artefact, e.g. mass_scale 0.9999 on an effect-free
  // staircase at 250 Hz: chi2 -19 of 6500) must not count as explaining all of it.
  const double excess_floor = std::sqrt(2.0 * std::max(1.0, n_tot));
  bool consistent = noise_consistent(chi2_tot0, base.fit.n() + base.hold.n(), opt);
  for (const auto& R : D.experiments) consistent = consistent && R.consistent_with_noise;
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
    // One job per candidate: its problem, the grid of starts and the result so far.
    struct Job {
      Effect effect;
      Problem Q;
      std::vector<std::vector<double>> starts;
      std::vector<std::pair<double, std::size_t>> screened;
      std::vector<double> z;
      double chi2 = INFINITY;
      FitOut fo;
      int iterations = 0;
      double seconds = 0;
      bool finalist = false;
    };
    std::vector<Job> jobs;
    for (Effect c : cands) {
      if (cur_e.on(c)) continue;
      const auto& info = effect_info(c);
      Job j;
      j.effect = c;
      j.Q = P;
      j.Q.base_e = cur_e;
      j.Q.base_e.enable(c);
      j.Q.fp = cur_fp;
      for (const auto& pi : info.params) {
        FreeP f;
        f.eid = pi.id; f.lo = pi.lower; f.hi = pi.upper; f.scale = pi.scale; f.name = info.name + "." + pi.name;
        j.Q.fp.push_back(f);
      }
      // Starts: the current estimate for everything already free, the grid for the new effect.
      j.starts = {cur_z};
      for (const auto& pi : info.params) {
        std::vector<std::vector<double>> next;
        for (const auto& s : j.starts)
          for (double v0 : pi.starts) { auto z = s; z.push_back(v0 / pi.scale); next.push_back(z); }
        j.starts = next;
      }
      jobs.push_back(std::move(j));
    }
    if (jobs.empty()) break;
    say("round " + std::to_string(round) + ": " + std::to_string(jobs.size()) +
        " candidates, first pass (best start, " + std::to_string(opt.screen_iterations) + " iterations)");
    auto to_result = [&](const Job& j) {
      const auto& info = effect_info(j.effect);
      CandidateResult cr;
      cr.effect = info.name;
      cr.round = round;
      cr.k = static_cast<int>(j.Q.fp.size());
      cr.chi2_fit = j.fo.fit.total();
      cr.chi2_holdout = j.fo.hold.total();
      cr.aic = cr.chi2_fit + 2.0 * cr.k;
      cr.bic = cr.chi2_fit + cr.k * lnn;
      cr.score = cr.bic + cr.chi2_holdout;
      cr.delta_score = cur_score - cr.score;
      cr.explained = (cur_chi2 - (cr.chi2_fit + cr.chi2_holdout)) / std::max(cur_chi2 - n_tot, excess_floor);
      model::ModelParamsT<double> p;
      apply(j.Q, j.fo.z.data(), p, cr.fitted);
      cr.nominal_params = p;
      for (std::size_t k = 0; k < j.Q.fp.size(); ++k)
        cr.params.push_back({j.Q.fp[k].name, j.fo.z[k] * j.Q.fp[k].scale, j.fo.sigma[k], 0});
      cr.seconds = j.seconds;
      cr.finalist = j.finalist;
      cr.iterations = j.iterations;
      return cr;
    };
    auto report = [&](const Job& j, const char* pass) {
      const auto cr = to_result(j);
      char b[400];
      std::snprintf(b, sizeof b, "  %-24s %s: chi2 fit %.6g, held-out %.6g, score gain %.4g, explains %.1f %% (%d iterations, %.1f s)",
                    cr.effect.c_str(), pass, cr.chi2_fit, cr.chi2_holdout, cr.delta_score, 100 * cr.explained,
                    j.iterations, j.seconds);
      say(b);
    };
    // First pass: every candidate, its best screened start, a few iterations.
    parallel_for(jobs.size(), opt.num_threads, [&](std::size_t k) {
      Job& j = jobs[k];
      const auto tc = Clock::now();
      j.screened = screen_starts(j.Q, j.starts);
      j.z = j.starts[j.screened.front().second];
      j.chi2 = optimise(j.Q, j.z, opt.screen_iterations, 1, &j.iterations);
      j.fo = finish(j.Q, j.z);
      j.seconds = seconds_since(tc);
      report(j, "pass 1");
    });
    // Finalists: the best first-pass scores, optimised to convergence from there and from the
    // next-best screened starts.
    std::vector<std::size_t> order(jobs.size());
    std::iota(order.begin(), order.end(), 0);
    auto score_of = [&](const Job& j) { return j.fo.fit.total() + j.Q.fp.size() * lnn + j.fo.hold.total(); };
    std::sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) { return score_of(jobs[a]) < score_of(jobs[b]); });
    const std::size_t nfin = std::min<std::size_t>(order.size(), static_cast<std::size_t>(std::max(2, opt.finalists)));
    for (std::size_t r = 0; r < nfin; ++r) jobs[order[r]].finalist = true;
    {
      std::string names;
      for (std::size_t r = 0; r < nfin; ++r) names += (r ? ", " : "") + effect_name(jobs[order[r]].effect);
      say("round " + std::to_string(round) + ": finalists " + names);
    }
    parallel_for(nfin, opt.num_threads, [&](std::size_t r) {
      Job& j = jobs[order[r]];
      const auto tc = Clock::now();
      std::vector<double> best_z = j.z;
      double best = optimise(j.Q, best_z, opt.max_iterations, 1, &j.iterations);
      const int more = std::min<int>(std::max(1, opt.optimise_starts), static_cast<int>(j.screened.size()));
      for (int s = 1; s < more; ++s) {
        std::vector<double> z = j.starts[j.screened[static_cast<std::size_t>(s)].second];
        const double c = optimise(j.Q, z, opt.max_iterations, 1, &j.iterations);
        if (c < best) { best = c; best_z = z; }
      }
      j.fo = finish(j.Q, best_z);
      j.seconds += seconds_since(tc);
      report(j, "final ");
    });
    std::vector<CandidateResult> results;
    for (const auto& j : jobs) results.push_back(to_result(j));
    std::sort(results.begin(), results.end(), [](const auto& a, const auto& b) {
      if (a.finalist != b.finalist) return a.finalist;
      return a.score < b.score;
    });
    const auto& c1 = results[0];
    const bool decisive = c1.delta_score > opt.decisive;
    // Clear margin: the runner-up is worse by the absolute margin and by 10 % of what the best
    // candidate still leaves unexplained (its excess chi-square over the noise).
    const double c1_excess = std::max(0.0, c1.chi2_fit + c1.chi2_holdout - n_tot);
    const bool margin_ok = results.size() < 2 ||
                           results[1].score - c1.score > std::max(opt.margin, 0.1 * c1_excess);
    for (auto& r : results) D.candidates.push_back(r);
    const double total_explained = (chi2_tot0 - (c1.chi2_fit + c1.chi2_holdout)) / std::max(chi2_tot0 - n_tot, excess_floor);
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
  const double final_explained = (chi2_tot0 - cur_chi2) / std::max(chi2_tot0 - n_tot, excess_floor);
  // Structure below the noise: some residual test flagged the records, but the residuals
  // carry no excess over the noise (the chi-square test passes on all data) and no candidate
  // explains a material part of it (none was named). Sampling the input (the model interpolates the measured V between
  // samples; the true V kinks between them) leaves such structure in effect-free records at
  // a few per cent of the noise variance; it is not a discrepancy the data can attribute.
  const bool below_noise = named.empty() && noise_consistent(chi2_tot0, base.fit.n() + base.hold.n(), opt);
  if (D.verdict.empty() && below_noise) {
    D.verdict = "no_discrepancy";
    std::string flagged;
    for (const auto& R : D.experiments)
      for (const auto& f : R.noise_failures) flagged += (flagged.empty() ? "" : ", ") + R.source + ":" + f;
    char b[200];
    std::snprintf(b, sizeof b, "chi2/n %.4g over all %zu samples is consistent with the noise and no candidate explains a material part of it",
                  chi2_tot0 / std::max(1.0, n_tot), base.fit.n() + base.hold.n());
    D.notes.push_back(std::string("residual structure below the noise level: ") + b + " (tests flagged: " + flagged + ")");
    say("residual structure below the noise level (chi2 consistent, no candidate named): no discrepancy");
  }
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
    const std::size_t nf = P.fit.size();
    parallel_for(nf + P.hold.size(), opt.num_threads, [&](std::size_t k) {
      analyse(k < nf ? P.fit[k] : P.hold[k - nf], k >= nf, {}, {}, false, D.experiments[k]);
    });
  }
  D.seconds = seconds_since(t0);
  say("verdict: " + D.verdict + (D.effects.empty() ? "" : " (" + D.effects.front() + (D.effects.size() > 1 ? " + " + D.effects[1] : "") + ")"));
  return D;
}

}  // namespace hasel::discrepancy
