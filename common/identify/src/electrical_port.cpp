// The electrical port from the measured current (i = d(C(q) V)/dt + leakage) and the force
// series of the quasi-static force fit: identify.hpp documents both. Kept apart from
// identify.cpp (the Ceres stages), which they do not share state with.
#include <Eigen/Dense>
#include <algorithm>
#include <cmath>

#include "hasel/identify/identify.hpp"
#include "hasel/model/hasel_model.hpp"

namespace hasel::identify {
ForceSeries force_series(const model::ModelParams& params, const PreparedExperiment& e,
                         ChargeSource charge) {
  ForceSeries o;
  const model::HaselModel mdl(params, e.mass_kg);
  o.F_e.assign(e.size(), 0.0);
  o.F_m.assign(e.size(), 0.0);
  o.valid = e.force_valid;
  for (std::size_t k = 0; k < e.size(); ++k) {
    if (!e.force_valid[k]) continue;
    const auto s = mdl.stroke_terms(e.q_force[k]);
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

namespace {
/// Central-difference dV/dt at sample k (matches a block-averaged current best).
double vdot_central(const PreparedExperiment& e, std::size_t k) {
  if (e.size() < 2) return 0.0;
  const std::size_t a = k > 0 ? k - 1 : 0, b = std::min(e.size() - 1, k + 1);
  return (e.v[b] - e.v[a]) / (e.t[b] - e.t[a]);
}
}  // namespace

PortEstimate fit_port(const std::vector<PreparedExperiment>& exps,
                      const model::ModelParams& params) {
  PortEstimate pe;
  const std::size_t E = exps.size();
  const int n = 3 + static_cast<int>(E);
  Eigen::MatrixXd AtA = Eigen::MatrixXd::Zero(n, n);
  Eigen::VectorXd Atb = Eigen::VectorXd::Zero(n);
  double btb = 0;
  std::vector<std::vector<double>> X1(E);
  for (std::size_t e = 0; e < E; ++e) {
    const auto& x = exps[e];
    const model::HaselModel mdl(params, x.mass_kg);
    X1[e].assign(x.size(), 0.0);
    for (std::size_t k = 0; k < x.size(); ++k) {
      // Samples with a usable qdot (derivative window inside the record, laser valid).
      if (!x.q_valid[k] || (x.qdot[k] == 0.0 && x.qddot[k] == 0.0)) continue;
      const double q = std::max(0.0, x.q_force[k]);
      const auto st = mdl.stroke_terms(q);
      const double vd = vdot_central(x, k);
      const double qd = q > 0.0 ? x.qdot[k] : 0.0;
      X1[e][k] = st.dC_dq * qd * x.v[k] + st.C * vd;
      Eigen::VectorXd row = Eigen::VectorXd::Zero(n);
      row(0) = X1[e][k];
      row(1) = vd;
      row(2) = x.v[k];
      row(3 + static_cast<int>(e)) = 1.0;
      const double w = 1.0 / std::max(x.sigma_i_A, 1e-12);
      AtA += w * w * row * row.transpose();
      Atb += w * w * row * x.i[k];
      btb += w * w * x.i[k] * x.i[k];
      ++pe.samples;
    }
  }
  if (pe.samples < static_cast<std::size_t>(10 * n)) return pe;
  // Column scaling for conditioning.
  Eigen::VectorXd sc = AtA.diagonal().cwiseSqrt();
  for (int k = 0; k < n; ++k)
    if (!(sc(k) > 0)) sc(k) = 1.0;
  const Eigen::MatrixXd M = sc.asDiagonal().inverse() * AtA * sc.asDiagonal().inverse();
  const Eigen::VectorXd beta =
      sc.asDiagonal().inverse() * M.ldlt().solve(sc.asDiagonal().inverse() * Atb);
  const double rss = std::max(0.0, btb - 2 * beta.dot(Atb) + beta.dot(AtA * beta));
  const double s2 = rss / std::max<double>(1, static_cast<double>(pe.samples) - n);
  const Eigen::MatrixXd cov =
      sc.asDiagonal().inverse() * M.inverse() * sc.asDiagonal().inverse() * s2;
  pe.fitted = true;
  pe.g_eps_r = beta(0) * params.eps_r;
  pe.g_eps_r_sigma = std::sqrt(cov(0, 0)) * params.eps_r;
  pe.C_par_F = beta(1);
  pe.C_par_sigma = std::sqrt(cov(1, 1));
  pe.G_leak_S = beta(2);
  pe.G_leak_sigma = std::sqrt(cov(2, 2));
  pe.eps_r = pe.g_eps_r;
  pe.gain = 1.0;
  for (std::size_t e = 0; e < E; ++e) pe.offset_A.push_back(beta(3 + static_cast<int>(e)));
  for (std::size_t e = 0; e < E; ++e) {
    const auto& x = exps[e];
    std::vector<double> ih(x.size(), 0.0);
    std::vector<std::uint8_t> m(x.size(), 0);
    for (std::size_t k = 0; k < x.size(); ++k) {
      if (!x.q_valid[k] || (x.qdot[k] == 0.0 && x.qddot[k] == 0.0)) continue;
      m[k] = 1;
      ih[k] = beta(0) * X1[e][k] + beta(1) * vdot_central(x, k) + beta(2) * x.v[k] + pe.offset_A[e];
    }
    pe.fit_i.push_back(fit_percent(x.i, ih, &m));
  }
  return pe;
}

ExperimentFit evaluate_fit(const model::ModelParams& params, const PreparedExperiment& e,
                           const QuasiStaticOptions& integrator, ChargeSource charge,
                           const DriftEstimate* drift, const PortEstimate* port,
                           double port_offset_A) {
  ExperimentFit f;
  f.source = e.source;
  f.mass_kg = e.mass_kg;
  f.samples = e.size();
  f.masked = static_cast<std::size_t>(std::count(e.q_valid.begin(), e.q_valid.end(), 0));
  const auto fs = force_series(params, e, charge);
  f.fit_force = fit_percent(fs.F_e, fs.F_m, &fs.valid);
  try {
    QuasiStaticOptions qo = integrator;
    qo.compute_current = true;
    const auto tr = simulate_quasi_static(params, e.mass_kg, e.t, e.v, qo);
    std::vector<double> qh = tr.q;
    if (drift)
      for (std::size_t k = 0; k < e.size(); ++k)
        qh[k] += drift->offset_m + drift->rate_m_per_s * (e.t[k] - e.t[0]);
    f.fit_q = fit_percent(e.q, qh, &e.q_valid);
    double ss = 0;
    std::size_t nv = 0;
    for (std::size_t k = 0; k < e.size(); ++k)
      if (e.q_valid[k]) {
        ss += std::pow(e.q[k] - qh[k], 2);
        ++nv;
      }
    f.rms_q_m = nv ? std::sqrt(ss / static_cast<double>(nv)) : std::nan("");
    std::vector<double> ih(e.size());
    const model::HaselModel mdl(params, e.mass_kg);
    for (std::size_t k = 0; k < e.size(); ++k) {
      if (port && port->fitted) {
        // Same regressors as fit_port, with the simulated stroke and velocity.
        const auto st = mdl.stroke_terms(tr.q[k]);
        const double vd = vdot_central(e, k);
        ih[k] = port->gain * (st.dC_dq * tr.qdot[k] * e.v[k] + st.C * vd) + port->C_par_F * vd +
                port->G_leak_S * e.v[k] + port_offset_A;
      } else {
        ih[k] = tr.i[k];
      }
    }
    f.fit_i = fit_percent(e.i, ih);
  } catch (const std::exception&) {
    f.fit_q = f.fit_i = std::nan("");
  }
  return f;
}

}  // namespace hasel::identify
