#include "hasel/control/metrics.hpp"

#include <Eigen/Dense>
#include <algorithm>
#include <cmath>

namespace hasel::control {
namespace {
constexpr double kPi = 3.14159265358979323846;

std::size_t index_at(const std::vector<double>& t, double ts) {
  return static_cast<std::size_t>(std::lower_bound(t.begin(), t.end(), ts - 1e-12) - t.begin());
}
}  // namespace

void fit_sine(const std::vector<double>& t, const std::vector<double>& x, double f_Hz,
              std::size_t i0, std::size_t i1, double* amplitude, double* phase) {
  const double w = 2 * kPi * f_Hz;
  Eigen::Matrix3d A = Eigen::Matrix3d::Zero();
  Eigen::Vector3d b = Eigen::Vector3d::Zero();
  for (std::size_t i = i0; i < i1; ++i) {
    const Eigen::Vector3d r(1.0, std::cos(w * t[i]), std::sin(w * t[i]));
    A += r * r.transpose();
    b += r * x[i];
  }
  const Eigen::Vector3d c = A.ldlt().solve(b);
  *amplitude = std::hypot(c[1], c[2]);
  *phase = std::atan2(c[1], c[2]);  // x = amp sin(w t + phase)
}

Metrics compute_metrics(const TraceView& tr, const Trajectory& ref,
                        const std::vector<std::pair<double, double>>& load_changes,
                        const MetricsConfig& cfg) {
  Metrics m;
  const auto n = tr.t.size();
  if (n == 0) return m;
  const auto& segs = ref.segments();
  double track_start = cfg.track_start_s;
  if (track_start < 0) track_start = segs.empty() ? 0 : segs.front().t0_s + segs.front().duration_s;
  double se = 0;
  std::size_t cnt = 0, sat = 0;
  m.v_min_V = tr.v[0];
  m.v_max_V = tr.v[0];
  for (std::size_t i = 0; i < n; ++i) {
    if (!std::isfinite(tr.q[i]) || !std::isfinite(tr.v[i])) m.finite = false;
    m.v_min_V = std::min(m.v_min_V, tr.v[i]);
    m.v_max_V = std::max(m.v_max_V, tr.v[i]);
    if (!(std::fabs(tr.v_unsat[i] - tr.v[i]) < 1e-9)) ++sat;
    if (tr.t[i] + 1e-12 < track_start) continue;
    const double e = tr.q[i] - tr.q_ref[i];
    m.max_abs_error_m = std::max(m.max_abs_error_m, std::fabs(e));
    se += e * e;
    ++cnt;
  }
  if (!m.finite) m.max_abs_error_m = std::numeric_limits<double>::infinity();
  m.rms_error_m = cnt ? std::sqrt(se / cnt) : 0;
  m.saturated_fraction = static_cast<double>(sat) / n;
  auto band_of = [&](double q_ref) {
    return std::max(cfg.band * std::fabs(q_ref), cfg.band_floor_m);
  };

  for (std::size_t k = 0; k < segs.size(); ++k) {
    const Segment& s = segs[k];
    const double t1 = s.t0_s + s.duration_s;
    const std::size_t i0 = index_at(tr.t, s.t0_s), i1 = index_at(tr.t, t1);
    if (i1 <= i0 + 2) continue;
    if (s.kind == SegmentKind::kHold || s.kind == SegmentKind::kStep) {
      const double level = s.kind == SegmentKind::kHold ? s.from_m : s.to_m;
      if (!(level > 0) || s.duration_s <= cfg.plateau_settle_s) continue;
      PlateauMetrics p;
      p.segment = static_cast<int>(k);
      p.label = s.label;
      p.t0_s = s.t0_s;
      p.t1_s = t1;
      p.q_ref_m = level;
      // The level this plateau was approached from: the start of the previous segment.
      double from = s.from_m;
      if (s.kind == SegmentKind::kHold && k > 0) from = segs[k - 1].from_m;
      const double dir = level >= from ? 1.0 : -1.0;
      double sum = 0;
      std::size_t c = 0;
      std::size_t last_out = i0;
      bool ever_out = false;
      double worst = 0;
      for (std::size_t i = i0; i < i1; ++i) {
        const double e = tr.q[i] - level;
        if (std::fabs(e) > band_of(level)) {
          last_out = i;
          ever_out = true;
        }
        worst = std::max(worst, dir * e);
        if (tr.t[i] >= s.t0_s + cfg.plateau_settle_s) {
          const double er = std::fabs(e) / level;
          p.max_er = std::max(p.max_er, er);
          sum += er;
          ++c;
        }
      }
      p.mean_er = c ? sum / c : 0;
      p.settling_s = !ever_out ? 0.0 : (last_out + 1 < i1 ? tr.t[last_out + 1] - s.t0_s : -1.0);
      p.overshoot = std::fabs(level - from) > 1e-9 ? worst / std::fabs(level - from) : 0.0;
      m.max_er_plateau = std::max(m.max_er_plateau, p.max_er);
      m.plateaus.push_back(p);
    } else if (s.kind == SegmentKind::kSine) {
      SineMetrics sm;
      sm.segment = static_cast<int>(k);
      sm.label = s.label;
      sm.frequency_Hz = s.components[0].frequency_Hz;
      const std::size_t j0 = index_at(tr.t, s.t0_s + cfg.sine_skip_periods / sm.frequency_Hz);
      if (j0 + 10 >= i1) continue;
      double ay, py, ar, pr;
      fit_sine(tr.t, tr.q, sm.frequency_Hz, j0, i1, &ay, &py);
      fit_sine(tr.t, tr.q_ref, sm.frequency_Hz, j0, i1, &ar, &pr);
      sm.amplitude_ratio = ar > 0 ? ay / ar : 0;
      double lag = (pr - py) * 180 / kPi;
      while (lag > 180) lag -= 360;
      while (lag <= -180) lag += 360;
      sm.phase_lag_deg = lag;
      for (std::size_t i = j0; i < i1; ++i)
        sm.max_error_m = std::max(sm.max_error_m, std::fabs(tr.q[i] - tr.q_ref[i]));
      m.sines.push_back(sm);
    }
  }

  for (std::size_t k = 0; k < load_changes.size(); ++k) {
    LoadEventMetrics le;
    le.t_s = load_changes[k].first;
    le.mass_kg = load_changes[k].second;
    const auto rs = ref(le.t_s);
    le.q_ref_m = rs.q_m;
    double t_end = ref.duration_s();
    if (rs.segment >= 0) t_end = segs[rs.segment].t0_s + segs[rs.segment].duration_s;
    if (k + 1 < load_changes.size()) t_end = std::min(t_end, load_changes[k + 1].first);
    t_end = std::min(t_end, tr.t.back());
    const std::size_t i0 = index_at(tr.t, le.t_s), i1 = index_at(tr.t, t_end);
    if (i1 <= i0 + 2) continue;
    std::size_t last_out = i0;
    bool ever_out = false;
    double sum = 0;
    std::size_t c = 0;
    for (std::size_t i = i0; i < i1; ++i) {
      const double e = tr.q[i] - tr.q_ref[i];
      le.peak_deviation_m = std::max(le.peak_deviation_m, std::fabs(e));
      if (std::fabs(e) > band_of(tr.q_ref[i])) {
        last_out = i;
        ever_out = true;
      }
      if (tr.t[i] >= t_end - cfg.ss_window_s) {
        sum += e;
        ++c;
      }
    }
    le.recovery_s = !ever_out ? 0.0 : (last_out + 1 < i1 ? tr.t[last_out + 1] - le.t_s : -1.0);
    le.ss_error_m = c ? sum / c : 0;
    m.loads.push_back(le);
  }
  return m;
}

}  // namespace hasel::control
