// identify(): the stages of the fit (force fit, output error, reduction to an identifiable set,
// the report). Longer than the ~600 lines the project aims at because the stages share the
// cost functors, StageProblem and the information matrix of this file's anonymous namespace;
// the electrical port (fit_port, force_series) is in electrical_port.cpp.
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

/// Parameters as Jets: unknown z_k carries lane k; theta = A z (FreeSet).
template <int N>
model::ModelParamsT<JetN<N>> jet_params(const model::ModelParams& base, const FreeSet& fs,
                                        const double* z) {
  std::vector<JetN<N>> zj(static_cast<std::size_t>(fs.size()));
  for (int k = 0; k < fs.size(); ++k) zj[static_cast<std::size_t>(k)] = JetN<N>(z[k], k);
  return fs.from_z_t<JetN<N>>(base.cast<JetN<N>>(), zj.data());
}

/// F_m - F_e at one sample (see identify.hpp): dH_s/dq + b qdot + m qddot + dH_c/dq + m g.
template <typename T>
T force_residual(const model::HaselModelT<T>& mdl, const model::StrokeTerms<T>& s,
                 const PreparedExperiment& e, std::size_t k, ChargeSource cs) {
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
  const T& m = mdl.mass();
  const T F_m = s.dHs_dq + s.b * T(e.qdot[k]);
  const T F_e = -m * T(e.qddot[k]) - dHc_dq - m * mdl.params().g_m_per_s2;
  return F_m - F_e;
}

/// One experiment's force-fit residuals (one per usable sample), weight 1/sigma_F.
template <int N>
class ForceCost final : public ceres::CostFunction {
 public:
  /// `fixed_geometry`: the geometry parameters are not unknowns, so the geometry at each
  /// measured stroke is solved once here (fixed_geometry.hpp) instead of at every evaluation.
  ForceCost(const PreparedExperiment& e, const model::ModelParams& base, const FreeSet& fs,
            ChargeSource cs, double weight, bool fixed_geometry)
      : e_(e), base_(base), fs_(fs), cs_(cs), w_(weight) {
    for (std::size_t k = 0; k < e.size(); ++k)
      if (e.force_valid[k]) idx_.push_back(k);
    if (fixed_geometry) {
      double hint = std::numeric_limits<double>::quiet_NaN();
      pts_.reserve(idx_.size());
      for (std::size_t k : idx_)
        pts_.push_back(geometry_point(base, e.q_force[k] / base.n_pouches, &hint));
    }
    set_num_residuals(static_cast<int>(idx_.size()));
    mutable_parameter_block_sizes()->push_back(fs.size());
  }

  bool Evaluate(double const* const* par, double* res, double** jac) const override {
    const int n = fs_.size();
    if (!jac || !jac[0]) {
      const model::HaselModel mdl(fs_.from_z(base_, par[0]), e_.mass_kg);
      for (std::size_t r = 0; r < idx_.size(); ++r) {
        res[r] = w_ * force_residual(mdl, terms(mdl, r), e_, idx_[r], cs_);
        if (!std::isfinite(res[r])) return false;
      }
      return true;
    }
    const model::HaselModelT<JetN<N>> mdl(jet_params<N>(base_, fs_, par[0]), JetN<N>(e_.mass_kg));
    for (std::size_t r = 0; r < idx_.size(); ++r) {
      const JetN<N> x = force_residual(mdl, terms(mdl, r), e_, idx_[r], cs_);
      res[r] = w_ * x.a;
      if (!std::isfinite(res[r])) return false;
      for (int k = 0; k < n; ++k) jac[0][r * n + k] = w_ * x.v[k];
    }
    return true;
  }

  std::size_t count() const { return idx_.size(); }

 private:
  template <typename T>
  model::StrokeTerms<T> terms(const model::HaselModelT<T>& mdl, std::size_t r) const {
    const T q(e_.q_force[idx_[r]]);
    return pts_.empty() ? mdl.stroke_terms(q) : stroke_terms_at(mdl, q, pts_[r]);
  }

  const PreparedExperiment& e_;
  model::ModelParams base_;
  FreeSet fs_;
  ChargeSource cs_;
  double w_;
  std::vector<std::size_t> idx_;
  std::vector<GeometryPoint> pts_;  ///< per residual, when the geometry is fixed
};

/// Scales of the drift unknowns (offset [m], rate [m/s]) so that they are O(1).
constexpr double kDriftOffsetScale = 1e-4;
constexpr double kDriftRateScale = 1e-5;

/// The scaled drift unknowns (d0, d1) of every experiment, started at each experiment's
/// estimated baseline offset and rate.
std::vector<double> initial_drift(const std::vector<PreparedExperiment>& exps) {
  std::vector<double> drift(2 * exps.size(), 0.0);
  for (std::size_t e = 0; e < exps.size(); ++e) {
    drift[2 * e] = exps[e].baseline_offset_m / kDriftOffsetScale;
    drift[2 * e + 1] = exps[e].baseline_rate_m_per_s / kDriftRateScale;
  }
  return drift;
}

/// One segment [k0, k1) of one experiment: output-error residuals (q - qhat - drift)/sigma_q on
/// valid laser samples, then (i - ihat)/sigma_i when the current is fitted. Parameter blocks:
/// z (the free model parameters) and, with drift, (d0, d1) of the experiment.
template <int N>
class OutputErrorCost final : public ceres::CostFunction {
 public:
  OutputErrorCost(const PreparedExperiment& e, const model::ModelParams& base, const FreeSet& fs,
                  bool fit_current, QuasiStaticOptions qs, std::size_t k0, std::size_t k1,
                  bool drift, const PortEstimate* port, double port_offset)
      : e_(e), base_(base), fs_(fs), fit_i_(fit_current), qs_(qs), k0_(k0), k1_(k1), drift_(drift) {
    qs_.compute_current = fit_current;
    t_.assign(e.t.begin() + static_cast<std::ptrdiff_t>(k0),
              e.t.begin() + static_cast<std::ptrdiff_t>(k1));
    v_.assign(e.v.begin() + static_cast<std::ptrdiff_t>(k0),
              e.v.begin() + static_cast<std::ptrdiff_t>(k1));
    for (std::size_t k = k0; k < k1; ++k)
      if (e.q_valid[k]) idx_.push_back(k);
    wq_ = 1.0 / std::max(e.sigma_q_m, 1e-9);
    wi_ = 1.0 / std::max(e.sigma_i_A, 1e-9);
    if (fit_i_) {
      gain_ = port && port->fitted ? port->gain : 1.0;
      i_extra_.assign(k1 - k0, 0.0);
      if (port && port->fitted)
        for (std::size_t k = k0; k < k1; ++k) {
          const double vd = k > 0 ? (e.v[k] - e.v[k - 1]) / (e.t[k] - e.t[k - 1]) : 0.0;
          i_extra_[k - k0] = port->C_par_F * vd + port->G_leak_S * e.v[k] + port_offset;
        }
    }
    set_num_residuals(static_cast<int>(idx_.size() + (fit_i_ ? k1 - k0 : 0)));
    mutable_parameter_block_sizes()->push_back(fs.size());
    if (drift_) mutable_parameter_block_sizes()->push_back(2);
  }

  bool Evaluate(double const* const* par, double* res, double** jac) const override {
    try {
      const double* d = drift_ ? par[1] : nullptr;
      double* jd = drift_ && jac ? jac[1] : nullptr;
      if (!jac || !jac[0]) {
        const auto tr = simulate_quasi_static(fs_.from_z(base_, par[0]), e_.mass_kg, t_, v_, qs_);
        return fill(tr, d, res, nullptr, jd);
      }
      const auto tr =
          simulate_quasi_static(jet_params<N>(base_, fs_, par[0]), e_.mass_kg, t_, v_, qs_);
      return fill(tr, d, res, jac[0], jd);
    } catch (const std::exception&) {
      return false;  // a trial point where the model cannot be evaluated: Ceres shrinks the step
    }
  }

 private:
  static double val(double x) { return x; }
  static double val(const JetN<N>& x) { return x.a; }

  template <typename T>
  bool fill(const QsTrajectory<T>& tr, const double* d, double* res, double* jac,
            double* jd) const {
    const int n = fs_.size();
    std::size_t r = 0;
    for (std::size_t k : idx_) {
      const double tt = e_.t[k] - e_.t[0];
      const double drift = d ? kDriftOffsetScale * d[0] + kDriftRateScale * d[1] * tt : 0.0;
      const T& mv = tr.q[k - k0_];
      res[r] = wq_ * (e_.q[k] - val(mv) - drift);
      if (jac) {
        if constexpr (!std::is_same_v<T, double>)
          for (int c = 0; c < n; ++c) jac[r * n + c] = -wq_ * mv.v[c];
      }
      if (jd) {
        jd[2 * r] = -wq_ * kDriftOffsetScale;
        jd[2 * r + 1] = -wq_ * kDriftRateScale * tt;
      }
      if (!std::isfinite(res[r++])) return false;
    }
    if (fit_i_)
      for (std::size_t k = k0_; k < k1_; ++k) {
        const T& mv = tr.i[k - k0_];
        res[r] = wi_ * (e_.i[k] - gain_ * val(mv) - i_extra_[k - k0_]);
        if (jac) {
          if constexpr (!std::is_same_v<T, double>)
            for (int c = 0; c < n; ++c) jac[r * n + c] = -wi_ * gain_ * mv.v[c];
        }
        if (jd) jd[2 * r] = jd[2 * r + 1] = 0.0;
        if (!std::isfinite(res[r++])) return false;
      }
    return true;
  }

  const PreparedExperiment& e_;
  model::ModelParams base_;
  FreeSet fs_;
  bool fit_i_;
  QuasiStaticOptions qs_;
  std::size_t k0_, k1_;
  bool drift_;
  std::vector<double> t_, v_, i_extra_;
  double gain_ = 1.0;
  double wq_ = 1, wi_ = 1;
  std::vector<std::size_t> idx_;
};

/// Cut points of an experiment at rest intervals: the voltage below 2 % of its largest |v| for
/// at least rest_s, cut a few samples before it rises again (the model is then at rest and
/// starts from its static equilibrium, as simulate_quasi_static does at t[0]).
std::vector<std::size_t> rest_cuts(const PreparedExperiment& e, double rest_s) {
  std::vector<std::size_t> cuts{0};
  double vmax = 0;
  for (double x : e.v) vmax = std::max(vmax, std::abs(x));
  const double thr = 0.02 * vmax;
  double low_since = e.t.empty() ? 0.0 : e.t[0];
  bool low = true;
  const std::size_t margin = 3, min_len = 50;
  for (std::size_t k = 0; k + 1 < e.size(); ++k) {
    const bool lk = std::abs(e.v[k]) < thr;
    if (lk && !low) low_since = e.t[k];
    low = lk;
    if (lk && std::abs(e.v[k + 1]) >= thr && e.t[k] - low_since >= rest_s && k > margin) {
      const std::size_t c = k - margin;
      if (c >= cuts.back() + min_len && e.size() - c >= min_len) cuts.push_back(c);
    }
  }
  cuts.push_back(e.size());
  return cuts;
}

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
  /// Geometry table of the output error's integrator (fixed geometry); outlives `problem`.
  std::shared_ptr<const GeometryTable> table;
  std::unique_ptr<ceres::Problem> problem;
  std::vector<double> z;
  std::vector<double> drift;  ///< 2 per experiment (output error with drift), scaled
  bool has_drift = false;
  std::vector<ceres::ResidualBlockId> blocks;
  std::vector<std::size_t> block_experiment;  ///< experiment of each block
  std::size_t residuals = 0;
  /// Parameter blocks in order: z, then the drift block of each experiment.
  std::vector<double*> parameter_blocks() {
    std::vector<double*> b{z.data()};
    if (has_drift)
      for (std::size_t e = 0; 2 * e < drift.size(); ++e) b.push_back(drift.data() + 2 * e);
    return b;
  }
};

/// Context of a build beyond z: drift start values, port (for the current residuals).
struct BuildExtras {
  const std::vector<double>* drift0 = nullptr;  ///< scaled, 2 per experiment
  const PortEstimate* port = nullptr;
};

StageProblem build(Stage stage, const std::vector<PreparedExperiment>& exps,
                   const model::ModelParams& base, const FreeSet& fs, std::vector<double> z0,
                   const IdentifyOptions& o, const std::vector<double>& force_weights,
                   const BuildExtras& x = {}) {
  StageProblem sp;
  // The geometry is fixed unless A is an unknown (the other geometry numbers never are).
  const bool fixed_geometry = o.reuse_geometry && std::find(fs.ids().begin(), fs.ids().end(),
                                                            Param::kAreaM2) == fs.ids().end();
  QuasiStaticOptions qs = o.integrator;
  qs.fixed_geometry = fixed_geometry;
  if (fixed_geometry && stage == Stage::kOutputError) {
    sp.table = std::make_shared<const GeometryTable>(base);
    qs.table = sp.table.get();
  }
  ceres::Problem::Options po;
  sp.problem = std::make_unique<ceres::Problem>(po);
  sp.z = std::move(z0);
  double* z = sp.z.data();
  sp.has_drift = stage == Stage::kOutputError && o.fit_drift;
  if (sp.has_drift) {
    sp.drift.assign(2 * exps.size(), 0.0);
    if (x.drift0) sp.drift = *x.drift0;
  }
  sp.problem->AddParameterBlock(z, fs.size());
  for (std::size_t e = 0; e < exps.size(); ++e) {
    std::vector<std::size_t> cuts{0, exps[e].size()};
    if (stage == Stage::kOutputError && o.split_at_rest) cuts = rest_cuts(exps[e], o.rest_split_s);
    for (std::size_t c = 0; c + 1 < cuts.size(); ++c) {
      const double port_offset =
          x.port && x.port->fitted && e < x.port->offset_A.size() ? x.port->offset_A[e] : 0.0;
      ceres::CostFunction* cf =
          stage == Stage::kForce
              ? make_cost<ForceCost>(fs.size(), exps[e], base, fs, o.charge, force_weights[e],
                                     fixed_geometry)
              : make_cost<OutputErrorCost>(fs.size(), exps[e], base, fs, o.fit_current, qs, cuts[c],
                                           cuts[c + 1], sp.has_drift, x.port, port_offset);
      if (cf->num_residuals() == 0) {
        delete cf;
        continue;
      }
      sp.residuals += static_cast<std::size_t>(cf->num_residuals());
      std::vector<double*> pb{z};
      if (sp.has_drift) pb.push_back(sp.drift.data() + 2 * e);
      sp.blocks.push_back(sp.problem->AddResidualBlock(cf, nullptr, pb));
      sp.block_experiment.push_back(e);
    }
  }
  if (sp.blocks.empty())
    throw std::invalid_argument(std::string("identify: no usable samples for the ") +
                                (stage == Stage::kForce ? "force" : "output-error") + " fit");
  if (sp.has_drift)
    for (std::size_t e = 0; e < exps.size(); ++e)
      if (!sp.problem->HasParameterBlock(sp.drift.data() + 2 * e)) {
        sp.problem->AddParameterBlock(sp.drift.data() + 2 * e, 2);
        sp.problem->SetParameterBlockConstant(sp.drift.data() + 2 * e);
      }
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
  // With bounds, a step that leaves the box is followed by a line search along the projected
  // step (Ceres). Its default cubic interpolation evaluates the full Jacobian at every trial;
  // quadratic interpolation needs only the cost.
  so.line_search_interpolation_type = o.cost_only_line_search ? ceres::QUADRATIC : ceres::CUBIC;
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

std::string percent(double x) {
  std::ostringstream s;
  s.precision(3);
  s << x << " %";
  return s.str();
}

double robust_sigma(std::vector<double> r) {
  if (r.empty()) return 1.0;
  for (double& x : r) x = std::abs(x);
  const auto mid = r.begin() + static_cast<std::ptrdiff_t>(r.size() / 2);
  std::nth_element(r.begin(), mid, r.end());
  return 1.4826 * *mid;
}

}  // namespace

namespace {

/// Marginal information of z (Schur complement of the nuisance drift columns) and the
/// covariance of all parameter blocks, from the Jacobian at the estimate.
struct Information {
  Eigen::MatrixXd full;      ///< J^T J over [z, drift...]
  Eigen::MatrixXd cov_full;  ///< pseudo-inverse (eigenvalues below 1e-14 of the largest dropped)
  std::vector<int> null_member;  ///< over z: part of a numerically null direction
};

Information information(StageProblem& sp, int n, int threads, double* cost,
                        std::vector<double>* residuals) {
  ceres::CRSMatrix crs;
  ceres::Problem::EvaluateOptions eo;
  eo.num_threads = std::max(1, threads);
  eo.parameter_blocks = sp.parameter_blocks();
  sp.problem->Evaluate(eo, cost, residuals, nullptr, &crs);
  const int m = crs.num_cols;
  Information inf;
  inf.full = Eigen::MatrixXd::Zero(m, m);
  for (int r = 0; r < crs.num_rows; ++r)
    for (int a = crs.rows[r]; a < crs.rows[r + 1]; ++a)
      for (int c = crs.rows[r]; c < crs.rows[r + 1]; ++c)
        inf.full(crs.cols[a], crs.cols[c]) += crs.values[a] * crs.values[c];
  // Bounds-constrained unknowns are still treated as free here (local information).
  Eigen::VectorXd d = inf.full.diagonal().cwiseSqrt();
  for (int k = 0; k < m; ++k)
    if (!(d(k) > 0)) d(k) = 1.0;
  const Eigen::MatrixXd Fn = d.asDiagonal().inverse() * inf.full * d.asDiagonal().inverse();
  Eigen::SelfAdjointEigenSolver<Eigen::MatrixXd> eig(Fn);
  const double lmax = eig.eigenvalues().maxCoeff();
  constexpr double kMinReciprocalCondition = 1e-12;
  Eigen::MatrixXd pinv = Eigen::MatrixXd::Zero(m, m);
  inf.null_member.assign(static_cast<std::size_t>(n), 0);
  for (int i = 0; i < m; ++i) {
    const double l = eig.eigenvalues()(i);
    if (l > kMinReciprocalCondition * lmax) {
      pinv += eig.eigenvectors().col(i) * eig.eigenvectors().col(i).transpose() / l;
    } else {
      for (int k = 0; k < n; ++k)
        if (std::abs(eig.eigenvectors()(k, i)) > 0.1)
          inf.null_member[static_cast<std::size_t>(k)] = 1;
    }
  }
  inf.cov_full = d.asDiagonal().inverse() * pinv * d.asDiagonal().inverse();
  return inf;
}

}  // namespace

IdentifyResult identify(const std::vector<PreparedExperiment>& exps,
                        const model::ModelParams& initial_in, const IdentifyOptions& o) {
  const auto t0 = Clock::now();
  if (exps.empty()) throw std::invalid_argument("identify: no experiments");
  if (!o.force_stage && !o.output_error_stage)
    throw std::invalid_argument("identify: both stages are disabled");
  ParamSpecs specs = o.specs ? *o.specs : default_specs(initial_in);
  model::ModelParams initial = initial_in;

  IdentifyResult res;
  // Electrical port from the current channel.
  if (o.port != PortMode::kNone) {
    const auto tp = Clock::now();
    res.port = fit_port(exps, initial);
    StageReport rep;
    rep.name = "port (current)";
    rep.time_s = seconds_since(tp);
    rep.residuals = res.port.samples;
    res.stages.push_back(rep);
    if (!res.port.fitted) {
      res.notes.push_back(
          "electrical port: too few usable current samples; eps_r kept at the start value");
    } else if (!(res.port.g_eps_r > 0)) {
      res.notes.push_back(
          "electrical port: the current gives a non-positive capacitance scale (g eps_r = " +
          std::to_string(res.port.g_eps_r) + "); eps_r kept at the start value");
      res.port.fitted = false;
    } else {
      initial.eps_r = res.port.g_eps_r;  // g = 1 (kCurrent) or the start of the joint fit
      if (o.port == PortMode::kCurrent) {
        specs[static_cast<std::size_t>(Param::kEpsR)].free = false;
      } else {
        specs[static_cast<std::size_t>(Param::kEpsR)].free = true;
      }
    }
  }

  auto fs = std::make_unique<FreeSet>(specs, initial, o.admissible);
  if (fs->size() == 0) throw std::invalid_argument("identify: no free parameter");
  res.free_ids = fs->ids();

  auto clamp_z = [&](std::vector<double>& z, const FreeSet& f) {
    for (int k = 0; k < f.size(); ++k)
      z[static_cast<std::size_t>(k)] = std::clamp(
          z[static_cast<std::size_t>(k)], std::isfinite(f.lower_z(k)) ? f.lower_z(k) : -1e300,
          std::isfinite(f.upper_z(k)) ? f.upper_z(k) : 1e300);
  };
  // Multi-start points (the first is the given start, moved inside the bounds).
  std::mt19937 rng(o.seed);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::vector<std::vector<double>> starts;
  {
    std::vector<double> z0 = fs->to_z(initial);
    const auto zc = z0;
    clamp_z(z0, *fs);
    for (int k = 0; k < fs->size(); ++k)
      if (z0[static_cast<std::size_t>(k)] != zc[static_cast<std::size_t>(k)])
        res.notes.push_back("start value of " + fs->unknown_name(k) +
                            " was outside its admissible bound; moved onto it");
    starts.push_back(z0);
  }
  for (int s = 1; s < std::max(1, o.starts); ++s) {
    std::vector<double> z = starts.front();
    for (int k = 0; k < fs->size(); ++k)
      z[static_cast<std::size_t>(k)] *= 1.0 + o.start_spread * u(rng);
    clamp_z(z, *fs);
    starts.push_back(z);
  }

  std::vector<double> weights(exps.size());
  for (std::size_t e = 0; e < exps.size(); ++e)
    weights[e] = 1.0 / (0.01 * exps[e].mass_kg * initial.g_m_per_s2);  // first guess: 1 % of mg

  std::vector<double> drift = initial_drift(exps);
  BuildExtras extras;
  extras.drift0 = &drift;
  extras.port = &res.port;

  auto run_multistart = [&](Stage stage, const std::vector<std::vector<double>>& zs,
                            const char* name, const std::vector<double>& w, const FreeSet& f,
                            const model::ModelParams& base) {
    const auto ts = Clock::now();
    StageReport rep;
    rep.name = name;
    rep.starts = static_cast<int>(zs.size());
    std::vector<double> best;
    double best_cost = std::numeric_limits<double>::infinity();
    for (std::size_t s = 0; s < zs.size(); ++s) {
      StageProblem sp = build(stage, exps, base, f, zs[s], o, w, extras);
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
        if (sp.has_drift) drift = sp.drift;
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
    auto best = run_multistart(Stage::kForce, starts, "force", weights, *fs, initial);
    if (best.empty()) throw std::runtime_error("identify: the force fit failed from every start");
    // Re-weight each experiment by its residual scale (robust), then refine once.
    {
      StageProblem sp = build(Stage::kForce, exps, initial, *fs, best, o, weights);
      for (std::size_t b = 0; b < sp.blocks.size(); ++b) {
        const auto r = block_residuals(sp, sp.blocks[b]);
        weights[sp.block_experiment[b]] *= 1.0 / std::max(robust_sigma(r), 1e-12);
      }
    }
    z = run_multistart(Stage::kForce, {best}, "force (re-weighted)", weights, *fs, initial);
    if (z.empty()) z = best;
  }
  if (o.output_error_stage) {
    std::vector<std::vector<double>> zs =
        o.force_stage ? std::vector<std::vector<double>>{z} : starts;
    auto best = run_multistart(Stage::kOutputError, zs, "output-error", weights, *fs, initial);
    if (best.empty()) {
      res.notes.push_back("output-error fit failed from every start; keeping the force fit");
    } else {
      z = best;
      final_stage = Stage::kOutputError;
    }
  }

  // Uncertainty of the final stage at the estimate; optionally reduce to an identifiable set.
  model::ModelParams base = initial;
  Eigen::MatrixXd cov_theta;
  std::vector<int> null_member;
  for (int round = 0;; ++round) {
    StageProblem sp = build(final_stage, exps, base, *fs, z, o, weights, extras);
    const int n = fs->size();
    res.params = fs->from_z(base, sp.z.data());
    double cost = 0;
    std::vector<double> all_r;
    const Information inf = information(sp, n, o.num_threads, &cost, &all_r);
    const int m = static_cast<int>(inf.full.rows());
    const double dof = std::max<double>(1.0, static_cast<double>(sp.residuals) - m);
    res.chi2_reduced = 2.0 * cost / dof;
    {
      double tau_sum = 0, w_sum = 0;
      for (auto b : sp.blocks) {
        auto r = block_residuals(sp, b);
        tau_sum += autocorrelation_time(r) * static_cast<double>(r.size());
        w_sum += static_cast<double>(r.size());
      }
      res.autocorrelation_time = std::max(1.0, tau_sum / w_sum);
    }
    const double inflate = std::max(1.0, res.chi2_reduced) * res.autocorrelation_time;
    const Eigen::MatrixXd cov_z = inf.cov_full.topLeftCorner(n, n);
    cov_theta = fs->A() * cov_z * fs->A().transpose() * inflate;
    null_member = inf.null_member;
    // Drift estimates.
    res.drifts.assign(exps.size(), DriftEstimate{});
    for (std::size_t e = 0; e < exps.size(); ++e) {
      auto& d = res.drifts[e];
      d.rest_offset_m = exps[e].baseline_offset_m;
      d.rest_rate_m_per_s = exps[e].baseline_rate_m_per_s;
      if (sp.has_drift) {
        d.fitted = true;
        d.offset_m = sp.drift[2 * e] * kDriftOffsetScale;
        d.rate_m_per_s = sp.drift[2 * e + 1] * kDriftRateScale;
        const int c = n + 2 * static_cast<int>(e);
        d.offset_sigma = std::sqrt(std::max(0.0, inf.cov_full(c, c) * inflate)) * kDriftOffsetScale;
        d.rate_sigma =
            std::sqrt(std::max(0.0, inf.cov_full(c + 1, c + 1) * inflate)) * kDriftRateScale;
      } else {
        d.offset_m = d.rest_offset_m;
        d.rate_m_per_s = d.rest_rate_m_per_s;
      }
    }
    // Active bounds.
    res.active_constraints.clear();
    for (int k = 0; k < n; ++k) {
      const double zk = sp.z[static_cast<std::size_t>(k)];
      for (bool lower : {true, false}) {
        const double bz = lower ? fs->lower_z(k) : fs->upper_z(k);
        if (std::isfinite(bz) && std::abs(zk - bz) <= 1e-6 * std::max(1.0, std::abs(bz)))
          res.active_constraints.push_back(fs->bound_text(k, lower));
      }
    }
    if (!o.reduce || round >= o.max_reductions || n <= 1) break;
    // Worst parameter: in a null direction, else the largest relative standard error.
    int worst = -1;
    double worst_rel = o.max_relative_sigma;
    std::string why;
    for (int k = 0; k < n; ++k) {
      const Param id = fs->ids()[static_cast<std::size_t>(k)];
      const double v = param_ref(res.params, id);
      const double sig = std::sqrt(std::max(0.0, cov_theta(k, k)));
      const double rel =
          null_member[static_cast<std::size_t>(k)] ? INFINITY : sig / std::max(std::abs(v), 1e-300);
      if (rel > worst_rel) {
        worst_rel = rel;
        worst = k;
        why = null_member[static_cast<std::size_t>(k)]
                  ? "in a numerically null direction of the Fisher information"
                  : "relative standard error " + percent(100 * rel) + " > " +
                        percent(100 * o.max_relative_sigma);
      }
    }
    if (worst < 0) break;
    const Param wid = fs->ids()[static_cast<std::size_t>(worst)];
    std::ostringstream msg;
    msg.precision(5);
    msg << "fixed " << param_name(wid) << " at " << param_ref(res.params, wid) << ": " << why;
    res.reductions.push_back(msg.str());
    specs[static_cast<std::size_t>(wid)].free = false;
    base = res.params;
    auto nfs = std::make_unique<FreeSet>(specs, base, o.admissible);
    if (nfs->size() == 0) break;
    z = nfs->to_z(base);
    clamp_z(z, *nfs);
    fs = std::move(nfs);
    // Refit the final stage from the current estimate with the reduced set.
    auto best =
        run_multistart(final_stage, {z},
                       final_stage == Stage::kForce ? "force (reduced)" : "output-error (reduced)",
                       weights, *fs, base);
    if (!best.empty()) z = best;
  }
  res.free_ids = fs->ids();
  const int n = fs->size();
  res.covariance = cov_theta;
  res.correlation.resize(n, n);
  for (int a = 0; a < n; ++a)
    for (int b = 0; b < n; ++b)
      res.correlation(a, b) =
          res.covariance(a, b) / std::sqrt(res.covariance(a, a) * res.covariance(b, b));
  for (int a = 0; a < n; ++a)
    for (int b = a + 1; b < n; ++b)
      if (std::abs(res.correlation(a, b)) > 0.9) {
        res.correlated.emplace_back(param_name(fs->ids()[static_cast<std::size_t>(a)]),
                                    param_name(fs->ids()[static_cast<std::size_t>(b)]));
        res.correlated_rho.push_back(res.correlation(a, b));
      }
  if (o.port == PortMode::kJoint && res.port.fitted) {
    res.port.eps_r = res.params.eps_r;
    res.port.gain = res.port.g_eps_r / res.params.eps_r;
    res.port.gain_assumed = false;
  }

  for (Param id : all_params()) {
    ParameterEstimate pe;
    pe.id = id;
    pe.name = param_name(id);
    pe.start = param_ref(initial_in, id);
    pe.value = param_ref(res.params, id);
    const auto it = std::find(fs->ids().begin(), fs->ids().end(), id);
    pe.free = it != fs->ids().end();
    for (const auto& r : res.reductions)
      if (r.rfind("fixed " + pe.name + " ", 0) == 0)
        pe.fixed_reason = r.substr(6 + pe.name.size() + 1);
    if (pe.free) {
      const int k = static_cast<int>(it - fs->ids().begin());
      pe.sigma = std::sqrt(std::max(0.0, res.covariance(k, k)));
      const double ref = std::max(std::abs(pe.value), 1e-300);
      if (null_member[static_cast<std::size_t>(k)]) {
        pe.identifiable = false;
        pe.sigma = std::numeric_limits<double>::infinity();
        pe.note =
            "in a null direction of the Fisher information (a combination of parameters is unseen)";
      } else if (!(pe.sigma <= o.max_relative_sigma * ref)) {
        pe.identifiable = false;
        pe.note = "not identifiable from these data (relative standard error " +
                  percent(100 * pe.sigma / ref) + ")";
      }
      for (int b = 0; b < n; ++b)
        if (b != k && std::abs(res.correlation(k, b)) > 0.99) {
          pe.note += std::string(pe.note.empty() ? "" : "; ") + "correlation " +
                     std::to_string(res.correlation(k, b)).substr(0, 6) + " with " +
                     param_name(fs->ids()[static_cast<std::size_t>(b)]);
        }
      if (!pe.identifiable) res.notes.push_back(pe.name + ": " + pe.note);
    }
    res.estimates.push_back(pe);
  }
  for (const auto& v : admissibility_violations(res.params))
    res.notes.push_back("NOT ADMISSIBLE: " + v);
  for (std::size_t e = 0; e < exps.size(); ++e)
    res.fits.push_back(evaluate_fit(res.params, exps[e], o.integrator, o.charge, &res.drifts[e],
                                    &res.port, res.port.fitted ? res.port.offset_A[e] : 0.0));
  res.total_time_s = seconds_since(t0);
  return res;
}

double output_error_cost(const std::vector<PreparedExperiment>& exps,
                         const model::ModelParams& params, const IdentifyOptions& o,
                         bool with_jacobian) {
  const ParamSpecs specs = o.specs ? *o.specs : default_specs(params);
  const FreeSet fs(specs, params, o.admissible);
  std::vector<double> drift = initial_drift(exps);
  BuildExtras x;
  x.drift0 = &drift;
  StageProblem sp = build(Stage::kOutputError, exps, params, fs, fs.to_z(params), o, {}, x);
  double cost = 0;
  ceres::Problem::EvaluateOptions eo;
  eo.num_threads = std::max(1, o.num_threads);
  ceres::CRSMatrix crs;
  sp.problem->Evaluate(eo, &cost, nullptr, nullptr, with_jacobian ? &crs : nullptr);
  return cost;
}

double force_fit_cost(const std::vector<PreparedExperiment>& exps, const model::ModelParams& params,
                      const IdentifyOptions& o, bool with_jacobian) {
  const ParamSpecs specs = o.specs ? *o.specs : default_specs(params);
  const FreeSet fs(specs, params, o.admissible);
  std::vector<double> w(exps.size());
  for (std::size_t e = 0; e < exps.size(); ++e)
    w[e] = 1.0 / (0.01 * exps[e].mass_kg * params.g_m_per_s2);
  StageProblem sp = build(Stage::kForce, exps, params, fs, fs.to_z(params), o, w);
  double cost = 0;
  ceres::Problem::EvaluateOptions eo;
  eo.num_threads = std::max(1, o.num_threads);
  ceres::CRSMatrix crs;
  sp.problem->Evaluate(eo, &cost, nullptr, nullptr, with_jacobian ? &crs : nullptr);
  return cost;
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
  const FreeSet fs(specs, params, /*admissible=*/false);
  const int n = fs.size();
  IdentifyOptions o;
  o.integrator = integrator;
  o.fit_drift = false;
  o.split_at_rest = false;
  std::vector<double> g(static_cast<std::size_t>(n), 0.0);
  if (exact) {
    StageProblem sp = build(Stage::kOutputError, exps, params, fs, fs.to_z(params), o, {});
    double cost = 0;
    std::vector<double> grad;
    ceres::Problem::EvaluateOptions eo;
    eo.num_threads = 1;
    sp.problem->Evaluate(eo, &cost, nullptr, &grad, nullptr);
    for (int k = 0; k < n; ++k)
      g[static_cast<std::size_t>(k)] = grad[static_cast<std::size_t>(k)] / fs.scale(k);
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
