// The fit record: one experiment at the rate the diagnosis fits it, chosen from the data.
//
// The quasi-static model needs far less than the 1-2 kHz a rig records, and every simulation
// of the diagnosis costs in proportion to the samples. Decimation by an odd factor f:
//   t_k, V_k   the native sample at the centre of block k (point samples: the model's input is
//              the linear interpolation of V, so V must not be smoothed);
//   q_k        mean of the f native samples of block k (centred on t_k): white noise sigma/sqrt f;
//   i_k        mean of the f native samples in (t_{k-1}, t_k]: the interval the model's current
//              at k (C dV/dt by the backward difference) represents; white noise sigma/sqrt f.
// The model's stroke is mapped onto the block mean by the second-order correction
//   q_k + w (q_{k+1} - 2 q_k + q_{k-1}),  w = (f^2 - 1) / (24 f^2),
// and a sensor delay is applied on the coarse grid by Catmull-Rom interpolation (error O(dt^4)),
// not linear interpolation (error dt^2 q''/8, which would bias the delay at coarse rates).
//
// The factor is validated on the nominal model: the nominal trajectory simulated at the native
// rate and decimated as above is compared with the nominal simulated at the coarse rate. The
// largest f is taken whose error stays below `max_rms_sigma` noise sigmas (rms) on all but
// `max_masked` of the samples; the samples where the error exceeds `mask_sigma` (V kinks not
// on the coarse grid, the sharpest transients) are masked out of the fit. f = 1 always passes.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "hasel/discrepancy/augmented.hpp"
#include "hasel/identify/experiment_data.hpp"

namespace hasel::discrepancy {

struct FitRateOptions {
  double rate_Hz = 0.0;       ///< > 0: fit at most this rate (no validation); 0: auto; < 0: native
  double min_rate_Hz = 50.0;  ///< auto never goes below this rate
  std::size_t min_samples = 400;  ///< nor below this many samples
  double mask_sigma = 0.25;       ///< decimation error masking a sample [noise sigmas]
  double max_masked = 0.06;       ///< largest fraction of masked samples
  double max_rms_sigma = 0.05;    ///< largest rms error on the unmasked samples [noise sigmas]
};

struct FitRecord {
  std::string source;
  double mass_kg = 0, dt_s = 0, native_rate_Hz = 0;
  int factor = 1;
  double curvature_weight = 0;  ///< w of the block-mean correction
  std::vector<double> t, v, q, i;
  std::vector<std::uint8_t> q_valid, i_valid;
  double sigma_q = 0, sigma_i = 0;                ///< noise at the fit rate
  double resolution_q_m = 0, resolution_i_A = 0;  ///< quantisation step of the data (0: none found)
  double masked_fraction = 0;                     ///< samples masked by the validation
  double err_rms_q = 0, err_rms_i = 0;  ///< validation error on the unmasked samples [sigmas]
  std::vector<LoadEvent> loads;         ///< load changes during the record (mass_kg at the start)
  bool input_hold = false;  ///< V held between samples (AugOptions::input_hold), native rate
  std::size_t size() const { return t.size(); }
};

/// Measured-stroke prediction on the record's grid: Catmull-Rom delay by tau (when `delay`)
/// and the block-mean correction of weight w.
template <typename T>
std::vector<T> measured_stroke(const std::vector<T>& q, bool delay, const T& tau, double dt,
                               double w) {
  using identify::detail::value_of;
  const long n = static_cast<long>(q.size());
  std::vector<T> d(q);
  if (delay) {
    const T u = tau / T(dt);
    const double ud = std::max(0.0, value_of(u));
    const long j0 = static_cast<long>(std::floor(ud));
    const T s = u - T(static_cast<double>(j0));
    auto at = [&](long j) { return q[static_cast<std::size_t>(std::clamp<long>(j, 0, n - 1))]; };
    const T s2 = s * s, s3 = s2 * s;
    for (long k = 0; k < n; ++k) {
      // Between P1 = q[a] and P2 = q[a - 1] (a = k - j0), fraction s towards P2.
      const long a = k - j0;
      const T& P0 = at(a + 1);
      const T& P1 = at(a);
      const T& P2 = at(a - 1);
      const T& P3 = at(a - 2);
      d[static_cast<std::size_t>(k)] =
          (T(2) * P1 + (P2 - P0) * s + (T(2) * P0 - T(5) * P1 + T(4) * P2 - P3) * s2 +
           (T(3) * P1 - P0 - T(3) * P2 + P3) * s3) /
          T(2);
    }
  }
  if (w == 0.0 || n < 3) return d;
  std::vector<T> o(d);
  for (long k = 1; k + 1 < n; ++k) {
    const auto j = static_cast<std::size_t>(k);
    o[j] = d[j] + T(w) * (d[j + 1] - T(2) * d[j] + d[j - 1]);
  }
  return o;
}

/// Simulation on a record's grid with its output operator (the sensor delay of `e` is applied
/// here, by measured_stroke, instead of by the simulator's linear interpolation). With
/// `interval_current` (decimated records, whose current is the mean over (t_k-1, t_k]) the
/// model's current is mapped onto that interval mean: its capacitive part C(q_k) (V_k -
/// V_k-1)/dt already is one; the rest (motional C' qdot V, branches, leakage; everything with
/// the current limit, whose current is algebraic in the state) is a point value at t_k and is
/// replaced by the trapezoid mean of the interval.
template <typename T>
AugTrajectory<T> simulate_record(const model::ModelParamsT<T>& p, EffectParamsT<T> e,
                                 double mass_kg, const std::vector<double>& t,
                                 const std::vector<double>& v, double dt, double w,
                                 const AugOptions& integ, bool interval_current = false,
                                 const std::vector<LoadEvent>& loads = {}) {
  const bool delay = e.on(Effect::kSensorDelay);
  const T tau = e[EffectParamId::kDelay];
  e.active &= ~(1u << static_cast<int>(Effect::kSensorDelay));
  // The baseline drift is added to the measured stroke here (simulate_augmented's q is
  // replaced); the current's output effects stay in the simulation (mapped below).
  EffectParamsT<T> drift = e;
  drift.active &= 1u << static_cast<int>(Effect::kSensorBaselineDrift);
  e.active &= ~(1u << static_cast<int>(Effect::kSensorBaselineDrift));
  auto tr = simulate_augmented<T>(p, e, mass_kg, t, v, integ, loads);
  tr.q = measured_stroke(tr.q_true, delay, tau, dt, w);
  if (drift.any()) {
    std::vector<T> none;
    model::add_output_effects(drift, 0.0, t, v, tr.q, none);
  }
  if (interval_current && tr.i.size() > 1) {
    const std::size_t n = tr.i.size();
    std::vector<T> cap(n, T(0));
    if (!e.on(Effect::kAmplifierCurrentLimit)) {
      const model::HaselModelT<T> mdl(p, T(mass_kg));
      for (std::size_t k = 1; k < n; ++k)
        cap[k] = mdl.stroke_terms(tr.q_true[k]).C * T((v[k] - v[k - 1]) / (t[k] - t[k - 1]));
    }
    std::vector<T> out(tr.i);
    for (std::size_t k = 1; k < n; ++k)
      out[k] = cap[k] + ((tr.i[k] - cap[k]) + (tr.i[k - 1] - cap[k - 1])) / T(2);
    tr.i = std::move(out);
  }
  return tr;
}

/// Decimates by the odd factor f (see the header comment); `i` is the current to use (offset
/// corrected), `sigma_i` its native noise. No validation, no mask beyond q_valid.
FitRecord decimate_record(const identify::PreparedExperiment& e, const std::vector<double>& i,
                          double sigma_i, int f);

/// Chooses the factor (auto: validated on the nominal model `p` + `effects`) and returns the
/// decimated record with its validation mask. `progress` gets one line.
FitRecord make_fit_record(const identify::PreparedExperiment& e, const std::vector<double>& i,
                          double sigma_i, const model::ModelParams& p, const EffectParams& effects,
                          const AugOptions& integ, bool use_current, const FitRateOptions& opt,
                          std::string* log = nullptr, const std::vector<LoadEvent>& loads = {});

}  // namespace hasel::discrepancy
