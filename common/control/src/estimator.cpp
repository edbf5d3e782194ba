#include "hasel/control/estimator.hpp"

#include <algorithm>
#include <cmath>

namespace hasel::control {
namespace {
constexpr double kPi = 3.14159265358979323846;
}

MomentumKalman::MomentumKalman(const model::ModelParams& params, double nominal_mass_kg,
                               KalmanConfig cfg)
    : model_(params, nominal_mass_kg), cfg_(cfg), mass_(nominal_mass_kg) {}

void MomentumKalman::reset(double q0_m, double t_s) {
  x_ = {q0_m, 0.0, 0.0};
  const double s2 = cfg_.q_noise_m * cfg_.q_noise_m;
  P_ = {{{s2, 0, 0}, {0, 1e-6, 0}, {0, 0, 1.0}}};
  t_ = t_s;
  started_ = true;
}

double MomentumKalman::model_accel(double q, double v, double Q) const {
  if (!cfg_.use_model) return 0.0;
  const double qc = std::clamp(q, 0.0, 0.98 * model_.full_zip_stroke());
  const model::State x{qc, mass_ * v, Q};
  const auto s = model_.stroke_terms(qc);
  const auto g = model_.gradient(x, s);
  double a = (-g.q - s.b * v) / mass_;
  // The contact at q = 0 carries what the springs do not: no downward acceleration at rest.
  if (q <= 0 && a < 0) a = 0;
  return a;
}

bool MomentumKalman::update(double t_s, double z, double Q_C) {
  if (!started_) reset(std::isfinite(z) ? z : 0.0, t_s);
  const double dt = t_s - t_;
  if (!std::isfinite(z) || !std::isfinite(Q_C) || !(dt >= 0)) return false;
  if (dt > 0) {
    // Predict: midpoint steps of the nonlinear model (q, v), d constant, none longer than
    // kMaxPredictionStep_s: one step over a 4 ms period (a 250 Hz rig) or a stalled one
    // diverged, the estimate reaching 1e8 m within a second of a 20 ms stall.
    const int n = std::max(1, static_cast<int>(std::ceil(dt / kMaxPredictionStep_s - 1e-9)));
    const double h = dt / n;
    for (int k = 0; k < n; ++k) {
      const double a0 = model_accel(x_[0], x_[1], Q_C) + x_[2];
      const double qm = x_[0] + 0.5 * h * x_[1], vm = x_[1] + 0.5 * h * a0;
      const double am = model_accel(qm, vm, Q_C) + x_[2];
      x_[0] += h * vm;
      x_[1] += h * am;
    }
    // Covariance with F = [[1 dt dt^2/2],[0 1 dt],[0 0 1]] and white noise on v' and d'.
    const double F[3][3] = {{1, dt, 0.5 * dt * dt}, {0, 1, dt}, {0, 0, 1}};
    double FP[3][3] = {}, Pn[3][3] = {};
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j)
        for (int k = 0; k < 3; ++k) FP[i][j] += F[i][k] * P_[k][j];
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j)
        for (int k = 0; k < 3; ++k) Pn[i][j] += FP[i][k] * F[j][k];
    const double qj = cfg_.jerk_psd, qa = cfg_.accel_psd;
    const double d2 = dt * dt, d3 = d2 * dt, d4 = d3 * dt, d5 = d4 * dt;
    Pn[0][0] += qj * d5 / 20 + qa * d3 / 3;
    Pn[0][1] += qj * d4 / 8 + qa * d2 / 2;
    Pn[1][0] = Pn[0][1];
    Pn[0][2] += qj * d3 / 6;
    Pn[2][0] = Pn[0][2];
    Pn[1][1] += qj * d3 / 3 + qa * dt;
    Pn[1][2] += qj * d2 / 2;
    Pn[2][1] = Pn[1][2];
    Pn[2][2] += qj * dt;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) P_[i][j] = Pn[i][j];
  }
  // Update with H = [1 0 0].
  const double S = P_[0][0] + cfg_.q_noise_m * cfg_.q_noise_m;
  const double K[3] = {P_[0][0] / S, P_[1][0] / S, P_[2][0] / S};
  const double innov = z - x_[0];
  // A prediction this far off, or a speed no actuator reaches, is a filter gone wrong, not a
  // measurement: start again at rest at the measured stroke (counted, for the summary).
  if (!std::isfinite(x_[0]) || !std::isfinite(x_[1]) || !std::isfinite(x_[2]) ||
      std::abs(innov) > kDivergedInnovation_m || std::abs(x_[1]) > kDivergedSpeed_mps) {
    reset(z, t_s);
    ++resets_;
    return true;
  }
  for (int i = 0; i < 3; ++i) x_[i] += K[i] * innov;
  double Pn[3][3];
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) Pn[i][j] = P_[i][j] - K[i] * P_[0][j];
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) P_[i][j] = 0.5 * (Pn[i][j] + Pn[j][i]);
  t_ = t_s;
  return true;
}

void FilteredDifferentiator::reset(double q0_m, double t_s) {
  y_ = q0_m;
  v_ = 0;
  t_ = t_s;
  started_ = true;
}

bool FilteredDifferentiator::update(double t_s, double z) {
  if (!started_) reset(std::isfinite(z) ? z : 0.0, t_s);
  const double dt = t_s - t_;
  if (!std::isfinite(z) || !(dt > 0)) return std::isfinite(z) && dt == 0;
  // y'' = w^2 (z - y) - 2 zeta w y' ; v = y'. Semi-implicit (symplectic) Euler in sub-steps
  // keeps it stable for w dt up to ~1.
  const int n = std::max(1, static_cast<int>(std::ceil(w_ * dt / 0.2)));
  const double h = dt / n;
  for (int k = 0; k < n; ++k) {
    // Implicit in the damping and stiffness terms for v: unconditionally stable.
    v_ = (v_ + h * w_ * w_ * (z - y_)) / (1 + h * 2 * zeta_ * w_ + h * h * w_ * w_);
    y_ += h * v_;
  }
  t_ = t_s;
  return true;
}

ChargeEstimator::ChargeEstimator(const model::ModelParams& params, ChargeMode mode,
                                 double correction_Hz)
    : model_(params, 0.2), mode_(mode), correction_Hz_(correction_Hz) {}

void ChargeEstimator::reset(double Q0_C, double t_s) {
  Q_ = Q0_C;
  t_ = t_s;
  started_ = true;
}

bool ChargeEstimator::update(double t_s, double q_m, double i_avg_A, double v_mon_V) {
  if (!std::isfinite(q_m) || !std::isfinite(v_mon_V)) return false;
  const double qc = std::clamp(q_m, 0.0, 0.98 * model_.full_zip_stroke());
  const double Q_alg = model_.capacitance(qc) * v_mon_V;
  if (!started_ || mode_ == ChargeMode::kCapacitance) {
    if (!started_) reset(Q_alg, t_s);
    Q_ = Q_alg;
    t_ = t_s;
    return true;
  }
  const double dt = t_s - t_;
  if (!std::isfinite(i_avg_A) || !(dt >= 0)) return false;
  Q_ += i_avg_A * dt;  // the monitor's period average integrates exactly
  // Drift correction: first-order pull towards C(q) V, exact discretisation of the rate.
  const double a = 1.0 - std::exp(-2 * kPi * correction_Hz_ * dt);
  Q_ += a * (Q_alg - Q_);
  t_ = t_s;
  return true;
}

}  // namespace hasel::control
