// Shared machinery of the stages (stages.hpp): a problem's simulation, chi-square, the bounded
// Ceres solve with exact Jacobians (Jets through the integrator), standard errors, threads.
#include <ceres/ceres.h>

#include <Eigen/Dense>
#include <algorithm>
#include <cstdio>
#include <exception>
#include <thread>

#include "hasel/discrepancy/stages.hpp"

namespace hasel::discrepancy::stages {
namespace {

template <typename T>
void apply_t(const Problem& P, const T* z, model::ModelParamsT<T>& p, EffectParamsT<T>& e) {
  p = P.base_p.cast<T>();
  e = P.base_e.map<T>([](double x) { return T(x); });
  for (std::size_t k = 0; k < P.fp.size(); ++k) {
    const T val = z[k] * T(P.fp[k].scale);
    if (P.fp[k].nominal)
      identify::param_ref(p, P.fp[k].nid) = val;
    else
      e[P.fp[k].eid] = val;
  }
}

template <typename T>
AugTrajectory<T> simulate_t(const Problem& P, const FitRecord& d, const T* z) {
  model::ModelParamsT<T> p;
  EffectParamsT<T> e;
  apply_t(P, z, p, e);
  AugOptions integ = P.integ;
  integ.input_hold = d.input_hold;
  return simulate_record<T>(p, e, d.mass_kg, d.t, d.v, d.dt_s, d.curvature_weight, integ,
                            d.factor > 1, d.loads);
}

template <typename T>
bool residuals(const Problem& P, const FitRecord& R, const T* z, T* r) {
  const auto tr = simulate_t(P, R, z);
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
  ExpCost(const Problem& P, const FitRecord& d) : P_(P), d_(d) {
    set_num_residuals(static_cast<int>((P.use_current ? 2 : 1) * d.size()));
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
  const FitRecord& d_;
};

}  // namespace

Progress::Progress(std::function<void(const std::string&)> sink)
    : sink_(std::move(sink)), t0_(std::chrono::steady_clock::now()) {}

double Progress::seconds() const {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0_).count();
}

void Progress::operator()(const std::string& s) const {
  if (!sink_) return;
  char buf[32];
  std::snprintf(buf, sizeof buf, "[%7.2f s] ", seconds());
  std::lock_guard<std::mutex> l(m_);
  sink_(buf + s);
}

void apply(const Problem& P, const double* z, model::ModelParams& p, EffectParams& e) {
  model::ModelParamsT<double> pt;
  apply_t(P, z, pt, e);
  p = pt;
}

AugTrajectory<double> simulate(const Problem& P, const FitRecord& d, const double* z) {
  return simulate_t<double>(P, d, z);
}

Chi2 chi2_of(const Problem& P, const std::vector<FitRecord>& set, const double* z) {
  Chi2 c;
  for (const auto& R : set) {
    const auto tr = simulate_t<double>(P, R, z);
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

std::vector<std::pair<double, std::size_t>> screen_starts(
    const Problem& P, const std::vector<std::vector<double>>& starts) {
  std::vector<std::pair<double, std::size_t>> screened;
  for (std::size_t s = 0; s < starts.size(); ++s)
    screened.push_back({chi2_of(P, P.fit, starts[s].data()).total(), s});
  std::sort(screened.begin(), screened.end());
  return screened;
}

double optimise(const Problem& P, std::vector<double>& z, int max_iterations, int threads,
                int* iterations) {
  const int nf = static_cast<int>(P.fp.size());
  if (nf == 0 || max_iterations <= 0) return chi2_of(P, P.fit, z.data()).total();
  ceres::Problem prob;
  for (const auto& d : P.fit) prob.AddResidualBlock(new ExpCost(P, d), nullptr, z.data());
  for (int k = 0; k < nf; ++k) {
    if (std::isfinite(P.fp[k].lo))
      prob.SetParameterLowerBound(z.data(), k, P.fp[k].lo / P.fp[k].scale);
    if (std::isfinite(P.fp[k].hi))
      prob.SetParameterUpperBound(z.data(), k, P.fp[k].hi / P.fp[k].scale);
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
    for (int k = 0; k < nf; ++k)
      inv[k] = inv[k] > 1e-14 * emax && inv[k] > 0 ? 1.0 / inv[k] : INFINITY;
    const Eigen::MatrixXd C = es.eigenvectors() * inv.asDiagonal() * es.eigenvectors().transpose();
    const double chi2r = best.fit.total() / std::max<double>(1.0, double(best.fit.n()) - nf);
    for (int k = 0; k < nf; ++k)
      best.sigma[static_cast<std::size_t>(k)] =
          std::sqrt(std::max(0.0, C(k, k)) * std::max(1.0, chi2r)) *
          P.fp[static_cast<std::size_t>(k)].scale;
  }
  return best;
}

FitOut run_fit(const Problem& P, const std::vector<std::vector<double>>& starts,
               const DiagnoseOptions& opt) {
  const auto screened = screen_starts(P, starts);
  std::vector<double> best_z = starts[screened.front().second];
  double best = INFINITY;
  int its = 0;
  const int nopt =
      std::min<int>(std::max(1, opt.optimise_starts), static_cast<int>(screened.size()));
  for (int s = 0; s < nopt && !P.fp.empty(); ++s) {
    std::vector<double> z = starts[screened[static_cast<std::size_t>(s)].second];
    const double c = optimise(P, z, opt.max_iterations, opt.num_threads, &its);
    if (c < best) {
      best = c;
      best_z = z;
    }
  }
  FitOut o = finish(P, best_z);
  o.iterations = its;
  return o;
}

std::vector<double> z_of(const std::vector<FreeP>& fp, const model::ModelParams& p,
                         const EffectParams& e) {
  std::vector<double> z;
  for (const auto& f : fp)
    z.push_back((f.nominal ? identify::param_ref(p, f.nid) : e[f.eid]) / f.scale);
  return z;
}

std::vector<FreeP> effect_free_params(Effect e) {
  const auto& info = effect_info(e);
  std::vector<FreeP> out;
  for (const auto& pi : info.params) {
    FreeP f;
    f.eid = pi.id;
    f.lo = pi.lower;
    f.hi = pi.upper;
    f.scale = pi.scale;
    f.name = info.name + "." + pi.name;
    out.push_back(f);
  }
  return out;
}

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

bool noise_consistent(double chi2, std::size_t n, const DiagnoseOptions& opt) {
  if (n == 0) return true;
  const double red = chi2 / static_cast<double>(n);
  return red <= 1.0 + std::max(opt.noise_tolerance, 5.0 * std::sqrt(2.0 / static_cast<double>(n)));
}

}  // namespace hasel::discrepancy::stages
