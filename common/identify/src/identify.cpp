#include "hasel/identify/identify.hpp"

#include <ceres/ceres.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <memory>
#include <random>
#include <sstream>

namespace hasel::identify {
namespace {

template <int N>
using JetN = ceres::Jet<double, N>;

using Clock = std::chrono::steady_clock;

double seconds_since(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

/// Parameters as Jets: free k carries d theta / d z_k = scale_k in lane k.
template <int N>
model::ModelParamsT<JetN<N>> jet_params(const model::ModelParams& base, const FreeSet& fs,
                                        const double* z) {
  auto p = base.cast<JetN<N>>();
  for (int k = 0; k < fs.size(); ++k) {
    JetN<N> x(fs.scale(k) * z[k]);
    x.v[k] = fs.scale(k);
    param_ref(p, fs.ids()[static_cast<std::size_t>(k)]) = x;
  }
  return p;
}

/// F_m - F_e at one sample (see identify.hpp): dH_s/dq + b qdot + m qddot + dH_c/dq + m g.
template <typename T>
T force_residual(const model::HaselModelT<T>& mdl, const PreparedExperiment& e, std::size_t k,
                 ChargeSource cs) {
  const auto s = mdl.stroke_terms(T(e.q[k]));
  T dHc_dq;
  if (cs == ChargeSource::kVoltage) {
    // Q/C = V - r i with i = d(C V)/dt (quasi-static, first order in r C; quasi_static.hpp),
    // then -Q^2 C'/(2 C^2) = -V_c^2 C'/2.
    const T i = s.dC_dq * T(e.qdot[k] * e.v[k]) + s.C * T(e.vdot[k]);
    const T Vc = T(e.v[k]) - mdl.params().r_ohm * i;
    dHc_dq = -Vc * Vc * s.dC_dq / T(2);
  } else {
    const double Q = e.Q_int[k];
    dHc_dq = -T(Q * Q) * s.dC_dq / (T(2) * s.C * s.C);  // eq. (13)
  }
  const T m = mdl.mass();
  const T F_m = s.dHs_dq + s.b * T(e.qdot[k]);
  const T F_e = -m * T(e.qddot[k]) - dHc_dq - m * mdl.params().g_m_per_s2;
  return F_m - F_e;
}

/// One experiment's force-fit residuals (one per usable sample), weight 1/sigma_F.
template <int N>
class ForceCost final : public ceres::CostFunction {
 public:
  ForceCost(const PreparedExperiment& e, const model::ModelParams& base, const FreeSet& fs,
            ChargeSource cs, double weight)
      : e_(e), base_(base), fs_(fs), cs_(cs), w_(weight) {
    for (std::size_t k = 0; k < e.size(); ++k)
      if (e.force_valid[k]) idx_.push_back(k);
    set_num_residuals(static_cast<int>(idx_.size()));
    mutable_parameter_block_sizes()->push_back(fs.size());
  }

  bool Evaluate(double const* const* par, double* res, double** jac) const override {
    const int n = fs_.size();
    if (!jac || !jac[0]) {
      const model::HaselModel mdl(fs_.from_z(base_, par[0]), e_.mass_kg);
      for (std::size_t r = 0; r < idx_.size(); ++r) {
        res[r] = w_ * force_residual(mdl, e_, idx_[r], cs_);
        if (!std::isfinite(res[r])) return false;
      }
      return true;
    }
    const model::HaselModelT<JetN<N>> mdl(jet_params<N>(base_, fs_, par[0]), JetN<N>(e_.mass_kg));
    for (std::size_t r = 0; r < idx_.size(); ++r) {
      const JetN<N> x = force_residual(mdl, e_, idx_[r], cs_);
      res[r] = w_ * x.a;
      if (!std::isfinite(res[r])) return false;
      for (int k = 0; k < n; ++k) jac[0][r * n + k] = w_ * x.v[k];
    }
    return true;
  }

  std::size_t count() const { return idx_.size(); }

 private:
  const PreparedExperiment& e_;
  model::ModelParams base_;
  FreeSet fs_;
  ChargeSource cs_;
  double w_;
  std::vector<std::size_t> idx_;
};

/// One experiment's output-error residuals: (q - qhat)/sigma_q on valid laser samples, then
/// (i - ihat)/sigma_i on all samples when the current is fitted.
template <int N>
class OutputErrorCost final : public ceres::CostFunction {
 public:
  OutputErrorCost(const PreparedExperiment& e, const model::ModelParams& base, const FreeSet& fs,
                  bool fit_current, QuasiStaticOptions qs)
      : e_(e), base_(base), fs_(fs), fit_i_(fit_current), qs_(qs) {
    qs_.compute_current = fit_current;
    for (std::size_t k = 0; k < e.size(); ++k)
      if (e.q_valid[k]) idx_.push_back(k);
    wq_ = 1.0 / std::max(e.sigma_q_m, 1e-9);
    wi_ = 1.0 / std::max(e.sigma_i_A, 1e-9);
    set_num_residuals(static_cast<int>(idx_.size() + (fit_i_ ? e.size() : 0)));
    mutable_parameter_block_sizes()->push_back(fs.size());
  }

  bool Evaluate(double const* const* par, double* res, double** jac) const override {
    try {
      if (!jac || !jac[0]) {
        const auto tr = simulate_quasi_static(fs_.from_z(base_, par[0]), e_.mass_kg, e_.t, e_.v, qs_);
        return fill(tr, res, nullptr);
      }
      const auto tr = simulate_quasi_static(jet_params<N>(base_, fs_, par[0]), e_.mass_kg, e_.t,
                                            e_.v, qs_);
      return fill(tr, res, jac[0]);
    } catch (const std::exception&) {
      return false;  // a trial point where the model cannot be evaluated: Ceres shrinks the step
    }
  }

 private:
  static double val(double x) { return x; }
  static double val(const JetN<N>& x) { return x.a; }

  template <typename T>
  bool fill(const QsTrajectory<T>& tr, double* res, double* jac) const {
    const int n = fs_.size();
    std::size_t r = 0;
    auto put = [&](const T& model_value, double measured, double w) {
      res[r] = w * (measured - val(model_value));
      if (jac) {
        if constexpr (!std::is_same_v<T, double>)
          for (int k = 0; k < n; ++k) jac[r * n + k] = -w * model_value.v[k];
      }
      return std::isfinite(res[r++]);
    };
    for (std::size_t k : idx_)
      if (!put(tr.q[k], e_.q[k], wq_)) return false;
    if (fit_i_)
      for (std::size_t k = 0; k < e_.size(); ++k)
        if (!put(tr.i[k], e_.i[k], wi_)) return false;
    return true;
  }

  const PreparedExperiment& e_;
  model::ModelParams base_;
  FreeSet fs_;
  bool fit_i_;
  QuasiStaticOptions qs_;
  double wq_ = 1, wi_ = 1;
  std::vector<std::size_t> idx_;
};

template <template <int> class Cost, typename... Args>
ceres::CostFunction* make_cost(int n_free, const Args&... args) {
  if (n_free <= 4) return new Cost<4>(args...);
  if (n_free <= 8) return new Cost<8>(args...);
  if (n_free <= 12) return new Cost<12>(args...);
  if (n_free <= 16) return new Cost<16>(args...);
  throw std::invalid_argument("identify: at most 16 free parameters");
}

class ProgressCallback final : public ceres::IterationCallback {
 public:
  ProgressCallback(const IdentifyOptions& o, std::string stage, int start, int starts,
                   Clock::time_point t0)
      : o_(o), stage_(std::move(stage)), start_(start), starts_(starts), t0_(t0) {}
  ceres::CallbackReturnType operator()(const ceres::IterationSummary& s) override {
    if (o_.progress)
      o_.progress({stage_, start_, starts_, s.iteration, s.cost, seconds_since(t0_)});
    return ceres::SOLVER_CONTINUE;
  }

 private:
  const IdentifyOptions& o_;
  std::string stage_;
  int start_, starts_;
  Clock::time_point t0_;
};

enum class Stage { kForce, kOutputError };

/// A built problem for one stage and one start.
struct StageProblem {
  std::unique_ptr<ceres::Problem> problem;
  std::vector<double> z;
  std::vector<ceres::ResidualBlockId> blocks;
  std::size_t residuals = 0;
};

StageProblem build(Stage stage, const std::vector<PreparedExperiment>& exps,
                   const model::ModelParams& base, const FreeSet& fs, std::vector<double> z0,
                   const IdentifyOptions& o, const std::vector<double>& force_weights) {
  StageProblem sp;
  sp.problem = std::make_unique<ceres::Problem>();
  sp.z = std::move(z0);
  double* z = sp.z.data();
  for (std::size_t e = 0; e < exps.size(); ++e) {
    ceres::CostFunction* c =
        stage == Stage::kForce
            ? make_cost<ForceCost>(fs.size(), exps[e], base, fs, o.charge, force_weights[e])
            : make_cost<OutputErrorCost>(fs.size(), exps[e], base, fs, o.fit_current,
                                         o.integrator);
    if (c->num_residuals() == 0) {
      delete c;
      continue;
    }
    sp.residuals += static_cast<std::size_t>(c->num_residuals());
    sp.blocks.push_back(sp.problem->AddResidualBlock(c, nullptr, z));
  }
  if (sp.blocks.empty())
    throw std::invalid_argument(std::string("identify: no usable samples for the ") +
                                (stage == Stage::kForce ? "force" : "output-error") + " fit");
  for (int k = 0; k < fs.size(); ++k) {
    if (std::isfinite(fs.lower_z(k))) sp.problem->SetParameterLowerBound(z, k, fs.lower_z(k));
    if (std::isfinite(fs.upper_z(k))) sp.problem->SetParameterUpperBound(z, k, fs.upper_z(k));
  }
  return sp;
}

ceres::Solver::Summary solve(StageProblem& sp, const IdentifyOptions& o, const std::string& name,
                             int start, int starts, Clock::time_point t0) {
  ceres::Solver::Options so;
  so.minimizer_type = ceres::TRUST_REGION;
  so.trust_region_strategy_type = ceres::LEVENBERG_MARQUARDT;
  so.linear_solver_type = ceres::DENSE_QR;
  so.max_num_iterations = o.max_iterations;
  so.num_threads = std::max(1, o.num_threads);
  // The optimum is flat along the poorly identified directions. A one-sigma move of the
  // estimate changes the cost by 1/2; with the cost ~ (number of residuals)/2 ~ 1e4, a relative
  // change of 1e-6 is ~0.01, i.e. a small fraction of a standard error.
  so.function_tolerance = 1e-6;
  so.parameter_tolerance = 1e-8;
  so.gradient_tolerance = 1e-14;
  so.logging_type = ceres::SILENT;
  ProgressCallback cb(o, name, start, starts, t0);
  so.callbacks.push_back(&cb);
  ceres::Solver::Summary summary;
  ceres::Solve(so, sp.problem.get(), &summary);
  return summary;
}

/// Residuals of one block at the current z.
std::vector<double> block_residuals(StageProblem& sp, ceres::ResidualBlockId b) {
  ceres::Problem::EvaluateOptions eo;
  eo.residual_blocks = {b};
  eo.num_threads = 1;
  double cost = 0;
  std::vector<double> r;
  sp.problem->Evaluate(eo, &cost, &r, nullptr, nullptr);
  return r;
}

/// Integrated autocorrelation time 1 + 2 sum rho_k (truncated where rho first drops below
/// 0.05): the factor by which coloured residuals inflate the variance of a least-squares fit.
double autocorrelation_time(const std::vector<double>& r) {
  const std::size_t n = r.size();
  if (n < 10) return 1.0;
  double mean = 0;
  for (double x : r) mean += x;
  mean /= static_cast<double>(n);
  double c0 = 0;
  for (double x : r) c0 += (x - mean) * (x - mean);
  if (!(c0 > 0)) return 1.0;
  double tau = 1.0;
  for (std::size_t lag = 1; lag < std::min<std::size_t>(n / 4, 2000); ++lag) {
    double c = 0;
    for (std::size_t k = lag; k < n; ++k) c += (r[k] - mean) * (r[k - lag] - mean);
    const double rho = c / c0;
    if (rho < 0.05) break;
    tau += 2.0 * rho;
  }
  return tau;
}

double robust_sigma(std::vector<double> r) {
  if (r.empty()) return 1.0;
  for (double& x : r) x = std::abs(x);
  const auto mid = r.begin() + static_cast<std::ptrdiff_t>(r.size() / 2);
  std::nth_element(r.begin(), mid, r.end());
  return 1.4826 * *mid;
}

std::string percent(double x) {
  std::ostringstream s;
  s.precision(3);
  s << x << " %";
  return s.str();
}

}  // namespace

ForceSeries force_series(const model::ModelParams& params, const PreparedExperiment& e,
                         ChargeSource charge) {
  ForceSeries o;
  const model::HaselModel mdl(params, e.mass_kg);
  o.F_e.assign(e.size(), 0.0);
  o.F_m.assign(e.size(), 0.0);
  o.valid = e.force_valid;
  for (std::size_t k = 0; k < e.size(); ++k) {
    if (!e.force_valid[k]) continue;
    const auto s = mdl.stroke_terms(e.q[k]);
    const double i = s.dC_dq * e.qdot[k] * e.v[k] + s.C * e.vdot[k];
    const double Vc = e.v[k] - params.r_ohm * i;
    const double dHc = charge == ChargeSource::kVoltage
                           ? -Vc * Vc * s.dC_dq / 2
                           : -e.Q_int[k] * e.Q_int[k] * s.dC_dq / (2 * s.C * s.C);
    o.F_m[k] = s.dHs_dq + s.b * e.qdot[k];
    o.F_e[k] = -e.mass_kg * e.qddot[k] - dHc - e.mass_kg * params.g_m_per_s2;
  }
  return o;
}

ExperimentFit evaluate_fit(const model::ModelParams& params, const PreparedExperiment& e,
                           const QuasiStaticOptions& integrator, ChargeSource charge) {
  ExperimentFit f;
  f.source = e.source;
  f.mass_kg = e.mass_kg;
  f.samples = e.size();
  f.masked = static_cast<std::size_t>(std::count(e.q_valid.begin(), e.q_valid.end(), 0));
  const auto fs = force_series(params, e, charge);
  f.fit_force = fit_percent(fs.F_e, fs.F_m, &fs.valid);
  try {
    const auto tr = simulate_quasi_static(params, e.mass_kg, e.t, e.v, integrator);
    f.fit_q = fit_percent(e.q, tr.q, &e.q_valid);
    f.fit_i = fit_percent(e.i, tr.i);
  } catch (const std::exception&) {
    f.fit_q = f.fit_i = std::nan("");
  }
  return f;
}

IdentifyResult identify(const std::vector<PreparedExperiment>& exps,
                        const model::ModelParams& initial, const IdentifyOptions& o) {
  const auto t0 = Clock::now();
  if (exps.empty()) throw std::invalid_argument("identify: no experiments");
  if (!o.force_stage && !o.output_error_stage)
    throw std::invalid_argument("identify: both stages are disabled");
  const ParamSpecs specs = o.specs ? *o.specs : default_specs(initial);
  const FreeSet fs(specs, initial);
  if (fs.size() == 0) throw std::invalid_argument("identify: no free parameter");
  const int n = fs.size();

  IdentifyResult res;
  res.free_ids = fs.ids();

  // Multi-start points (the first is the given start).
  std::mt19937 rng(o.seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<std::vector<double>> starts;
  starts.push_back(fs.to_z(initial));
  for (int s = 1; s < std::max(1, o.starts); ++s) {
    std::vector<double> z = starts.front();
    for (int k = 0; k < n; ++k) {
      z[k] *= 1.0 + o.start_spread * u(rng);
      z[k] = std::clamp(z[k], std::isfinite(fs.lower_z(k)) ? fs.lower_z(k) : -1e300,
                        std::isfinite(fs.upper_z(k)) ? fs.upper_z(k) : 1e300);
    }
    starts.push_back(z);
  }

  std::vector<double> weights(exps.size());
  for (std::size_t e = 0; e < exps.size(); ++e)
    weights[e] = 1.0 / (0.01 * exps[e].mass_kg * initial.g_m_per_s2);  // first guess: 1 % of mg

  auto run_multistart = [&](Stage stage, const std::vector<std::vector<double>>& zs,
                            const char* name, const std::vector<double>& w) {
    const auto ts = Clock::now();
    StageReport rep;
    rep.name = name;
    rep.starts = static_cast<int>(zs.size());
    std::vector<double> best;
    double best_cost = std::numeric_limits<double>::infinity();
    for (std::size_t s = 0; s < zs.size(); ++s) {
      StageProblem sp = build(stage, exps, initial, fs, zs[s], o, w);
      const auto sum = solve(sp, o, name, static_cast<int>(s), static_cast<int>(zs.size()), t0);
      rep.iterations += static_cast<int>(sum.iterations.size());
      rep.jacobian_evaluations += sum.num_jacobian_evaluations;
      rep.residual_evaluations += sum.num_residual_evaluations;
      rep.jacobian_time_s += sum.jacobian_evaluation_time_in_seconds;
      rep.residual_time_s += sum.residual_evaluation_time_in_seconds;
      rep.linear_solver_time_s += sum.linear_solver_time_in_seconds;
      rep.residuals = sp.residuals;
      if (s == 0) rep.initial_cost = sum.initial_cost;
      if (std::isfinite(sum.final_cost) && sum.final_cost < best_cost &&
          sum.termination_type != ceres::FAILURE) {
        best_cost = sum.final_cost;
        best = sp.z;
      }
    }
    rep.final_cost = best_cost;
    rep.time_s = seconds_since(ts);
    res.stages.push_back(rep);
    return best;
  };

  std::vector<double> z = starts.front();
  Stage final_stage = Stage::kForce;
  if (o.force_stage) {
    auto best = run_multistart(Stage::kForce, starts, "force", weights);
    if (best.empty()) throw std::runtime_error("identify: the force fit failed from every start");
    // Re-weight each experiment by its residual scale (robust), then refine once.
    {
      StageProblem sp = build(Stage::kForce, exps, initial, fs, best, o, weights);
      std::size_t b = 0;
      for (std::size_t e = 0; e < exps.size() && b < sp.blocks.size(); ++e) {
        if (std::count(exps[e].force_valid.begin(), exps[e].force_valid.end(), 1) == 0) continue;
        const auto r = block_residuals(sp, sp.blocks[b++]);
        weights[e] *= 1.0 / std::max(robust_sigma(r), 1e-12);
      }
    }
    z = run_multistart(Stage::kForce, {best}, "force (re-weighted)", weights);
    if (z.empty()) z = best;
  }
  if (o.output_error_stage) {
    std::vector<std::vector<double>> zs = o.force_stage ? std::vector<std::vector<double>>{z} : starts;
    auto best = run_multistart(Stage::kOutputError, zs, "output-error", weights);
    if (best.empty()) {
      res.notes.push_back("output-error fit failed from every start; keeping the force fit");
    } else {
      z = best;
      final_stage = Stage::kOutputError;
    }
  }

  // Uncertainty of the final stage at the estimate.
  StageProblem sp = build(final_stage, exps, initial, fs, z, o, weights);
  res.params = fs.from_z(initial, sp.z.data());
  double cost = 0;
  ceres::CRSMatrix crs;
  ceres::Problem::EvaluateOptions eo;
  eo.num_threads = std::max(1, o.num_threads);
  std::vector<double> all_r;
  sp.problem->Evaluate(eo, &cost, &all_r, nullptr, &crs);
  const double dof = std::max<double>(1.0, static_cast<double>(sp.residuals) - n);
  res.chi2_reduced = 2.0 * cost / dof;
  {
    double tau_sum = 0, w_sum = 0;
    for (auto b : sp.blocks) {
      auto r = block_residuals(sp, b);
      // Only the q (or force) part is a time series of one channel; take the first samples.
      tau_sum += autocorrelation_time(r) * static_cast<double>(r.size());
      w_sum += static_cast<double>(r.size());
    }
    res.autocorrelation_time = std::max(1.0, tau_sum / w_sum);
  }
  Eigen::MatrixXd JtJ = Eigen::MatrixXd::Zero(n, n);
  for (int r = 0; r < crs.num_rows; ++r)
    for (int a = crs.rows[r]; a < crs.rows[r + 1]; ++a)
      for (int c = crs.rows[r]; c < crs.rows[r + 1]; ++c)
        JtJ(crs.cols[a], crs.cols[c]) += crs.values[a] * crs.values[c];
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(JtJ);
  const double lmax = eig.eigenvalues().maxCoeff();
  constexpr double kMinReciprocalCondition = 1e-14;
  std::vector<int> null_member(n, 0);
  for (int i = 0; i < n; ++i) {
    if (eig.eigenvalues()(i) > kMinReciprocalCondition * lmax) continue;
    for (int k = 0; k < n; ++k)
      if (std::abs(eig.eigenvectors()(k, i)) > 0.1) null_member[k] = 1;
  }
  Eigen::MatrixXd cov_z = Eigen::MatrixXd::Constant(n, n, std::nan(""));
  {
    ceres::Covariance::Options co;
    co.algorithm_type = ceres::DENSE_SVD;
    co.null_space_rank = -1;
    co.min_reciprocal_condition_number = kMinReciprocalCondition;
    co.num_threads = std::max(1, o.num_threads);
    ceres::Covariance cov(co);
    const double* zp = sp.z.data();
    std::vector<std::pair<const double*, const double*>> blocks{{zp, zp}};
    if (cov.Compute(blocks, sp.problem.get())) {
      Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> c(n, n);
      cov.GetCovarianceBlock(zp, zp, c.data());
      cov_z = c;
    } else {
      res.notes.push_back("ceres::Covariance failed: standard errors unavailable");
    }
  }
  const double inflate = std::max(1.0, res.chi2_reduced) * res.autocorrelation_time;
  res.covariance.resize(n, n);
  for (int a = 0; a < n; ++a)
    for (int b = 0; b < n; ++b)
      res.covariance(a, b) = cov_z(a, b) * fs.scale(a) * fs.scale(b) * inflate;
  res.correlation.resize(n, n);
  for (int a = 0; a < n; ++a)
    for (int b = 0; b < n; ++b)
      res.correlation(a, b) =
          res.covariance(a, b) / std::sqrt(res.covariance(a, a) * res.covariance(b, b));

  for (Param id : all_params()) {
    ParameterEstimate pe;
    pe.id = id;
    pe.name = param_name(id);
    pe.start = param_ref(initial, id);
    pe.value = param_ref(res.params, id);
    const auto it = std::find(fs.ids().begin(), fs.ids().end(), id);
    pe.free = it != fs.ids().end();
    if (pe.free) {
      const int k = static_cast<int>(it - fs.ids().begin());
      pe.sigma = std::sqrt(res.covariance(k, k));
      const double ref = std::max(std::abs(pe.value), fs.scale(k));
      if (JtJ(k, k) <= 1e-30 * std::max(1.0, JtJ.diagonal().maxCoeff())) {
        pe.identifiable = false;
        pe.sigma = std::numeric_limits<double>::infinity();
        pe.note = "no influence on the fitted outputs";
      } else if (null_member[k]) {
        pe.identifiable = false;
        pe.sigma = std::numeric_limits<double>::infinity();
        pe.note = "in a null direction of the Jacobian (a combination of parameters is unseen)";
      } else if (!(pe.sigma <= ref)) {
        pe.identifiable = false;
        pe.note = "not identifiable from these data (standard error " + percent(100 * pe.sigma / ref) + ")";
      }
      for (int b = 0; b < n; ++b)
        if (b != k && std::abs(res.correlation(k, b)) > 0.99) {
          pe.note += std::string(pe.note.empty() ? "" : "; ") + "correlation " +
                     std::to_string(res.correlation(k, b)).substr(0, 6) + " with " +
                     param_name(fs.ids()[static_cast<std::size_t>(b)]);
        }
      if (!pe.identifiable) res.notes.push_back(pe.name + ": " + pe.note);
    }
    res.estimates.push_back(pe);
  }
  for (const auto& e : exps) res.fits.push_back(evaluate_fit(res.params, e, o.integrator, o.charge));
  res.total_time_s = seconds_since(t0);
  return res;
}

std::vector<double> output_error_gradient(const std::vector<PreparedExperiment>& exps,
                                          const model::ModelParams& params,
                                          const std::vector<Param>& free_ids, bool exact,
                                          double fd_step, const QuasiStaticOptions& integrator) {
  ParamSpecs specs = default_specs(params);
  for (auto& s : specs) {
    s.free = false;
    s.lower = -std::numeric_limits<double>::infinity();
    s.upper = std::numeric_limits<double>::infinity();
  }
  for (Param id : free_ids) specs[static_cast<std::size_t>(id)].free = true;
  const FreeSet fs(specs, params);
  const int n = fs.size();
  IdentifyOptions o;
  o.integrator = integrator;
  std::vector<double> g(static_cast<std::size_t>(n), 0.0);
  if (exact) {
    StageProblem sp = build(Stage::kOutputError, exps, params, fs, fs.to_z(params), o, {});
    double cost = 0;
    std::vector<double> grad;
    ceres::Problem::EvaluateOptions eo;
    eo.num_threads = 1;
    sp.problem->Evaluate(eo, &cost, nullptr, &grad, nullptr);
    for (int k = 0; k < n; ++k) g[static_cast<std::size_t>(k)] = grad[static_cast<std::size_t>(k)] / fs.scale(k);
    return g;
  }
  auto cost_at = [&](const model::ModelParams& p) {
    double c = 0;
    for (const auto& e : exps) {
      const auto tr = simulate_quasi_static(p, e.mass_kg, e.t, e.v, integrator);
      const double w = 1.0 / std::max(e.sigma_q_m, 1e-9);
      for (std::size_t k = 0; k < e.size(); ++k)
        if (e.q_valid[k]) c += 0.5 * std::pow(w * (e.q[k] - tr.q[k]), 2);
    }
    return c;
  };
  for (int k = 0; k < n; ++k) {
    const Param id = fs.ids()[static_cast<std::size_t>(k)];
    const double x = param_ref(params, id);
    const double h = fd_step * std::max(std::abs(x), 1e-12);
    model::ModelParams a = params, b = params;
    param_ref(a, id) = x + h;
    param_ref(b, id) = x - h;
    g[static_cast<std::size_t>(k)] = (cost_at(a) - cost_at(b)) / (2 * h);
  }
  return g;
}

}  // namespace hasel::identify
