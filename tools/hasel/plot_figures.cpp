#include "plot_figures.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <map>
#include <stdexcept>

#include "hasel/control/config_files.hpp"
#include "hasel/identify/experiment_data.hpp"
#include "hasel/identify/quasi_static.hpp"
#include "hasel/plot/comparison.hpp"

namespace hasel::cli {
namespace {

namespace fs = std::filesystem;

std::string fmt(const char* f, double x) {
  char b[64];
  std::snprintf(b, sizeof b, f, x);
  return b;
}

// Holds and ramps from a sampled piecewise-linear q_ref (fallback without a scenario).
control::Trajectory trajectory_from_samples(const std::vector<double>& t,
                                            const std::vector<double>& qr) {
  control::Trajectory tr(qr.empty() ? 0.0 : qr.front());
  if (t.size() < 2) return tr;
  const double tol =
      1e-10;  // [m] per sample: a change of slope smaller than this is the same segment
  std::size_t i0 = 0;
  auto close = [&](std::size_t a, std::size_t b) {  // segment over samples a..b
    const double d = t[b] - t[a];
    if (d <= 0) return;
    if (std::fabs(qr[b] - qr[a]) < tol)
      tr.hold(d);
    else
      tr.ramp(qr[b], d);
  };
  for (std::size_t i = 1; i + 1 < t.size(); ++i) {
    const double d0 = qr[i] - qr[i - 1], d1 = qr[i + 1] - qr[i];
    const double h0 = t[i] - t[i - 1], h1 = t[i + 1] - t[i];
    if (!(h0 > 0 && h1 > 0)) continue;
    if (std::fabs(d1 - d0 * h1 / h0) > tol) {  // slope changes at sample i
      close(i0, i);
      i0 = i;
    }
  }
  close(i0, t.size() - 1);
  return tr;
}

bool all_finite(const std::vector<double>& v) {
  for (double x : v)
    if (!std::isfinite(x)) return false;
  return !v.empty();
}

bool varies(const std::vector<double>& v) {
  double lo = INFINITY, hi = -INFINITY;
  for (double x : v)
    if (std::isfinite(x)) {
      lo = std::min(lo, x);
      hi = std::max(hi, x);
    }
  return hi > lo;
}

}  // namespace

std::string safe_file_part(std::string s) {
  s = fs::path(s).filename().string();
  for (char& c : s)
    if (!std::isalnum(static_cast<unsigned char>(c)) && c != '-' && c != '_') c = '_';
  return s;
}

CsvMetrics csv_metrics(const io::Experiment& e, const std::string& scenario_arg) {
  if (!e.has("q_ref_m"))
    throw std::runtime_error(e.source + ": no q_ref_m column (a closed-loop run is needed)");
  CsvMetrics r;
  r.t = e.column("t_s");
  // Lockstep recordings: sample times are simulation times; shift to the reference's clock.
  if (e.meta.contains("t0_sample_time_ns") && e.meta["t0_sample_time_ns"].is_number()) {
    const double t0 = e.meta["t0_sample_time_ns"].get<double>() * 1e-9;
    if (t0 != 0 && std::fabs(t0) < 1e6) {
      for (double& x : r.t) x += t0;
    }
  }
  r.q_name = e.has("q_true_m") && all_finite(e.column("q_true_m")) ? "q_true_m" : "q_m";
  r.v_name = e.has("v_cmd_V") ? "v_cmd_V" : "v_V";
  const auto& q = e.column(r.q_name);
  const auto& qr = e.column("q_ref_m");
  const auto& v = e.column(r.v_name);
  r.scenario = scenario_arg;
  if (r.scenario.empty() && e.meta.contains("scenario") && e.meta["scenario"].is_string()) {
    r.scenario = e.meta["scenario"].get<std::string>();
    if (!fs::exists(r.scenario)) {
      r.note = "scenario " + r.scenario + " of the sidecar not found: segments from q_ref_m";
      r.scenario.clear();
    }
  }
  control::Trajectory ref;
  control::MetricsConfig mc;
  if (!r.scenario.empty()) {
    const auto sf = control::load_scenario_file(r.scenario);
    ref = sf.config.reference;
    mc = sf.config.metrics;
    for (const auto& l : sf.config.plant.load_changes) r.loads.emplace_back(l.t_s, l.mass_kg);
  } else {
    ref = trajectory_from_samples(r.t, qr);
  }
  r.metrics = control::compute_metrics({r.t, q, qr, v, v}, ref, r.loads, mc);
  return r;
}

plot::Figure tracking_figure(const io::Experiment& e, const CsvMetrics& cm) {
  const auto& m = cm.metrics;
  const auto& t = cm.t;
  const std::size_t n = t.size();
  std::string kind = "ramps and plateaus (Fig. 8 layout)";
  if (!m.sines.empty()) kind = "sine tracking (Fig. 9/10 layout)";
  if (!m.loads.empty()) kind = "load steps (Fig. 11 layout)";
  plot::Figure f;
  std::string ctl = e.meta.value("controller", std::string());
  if (ctl.empty() && e.meta.contains("controller_file") && e.meta["controller_file"].is_string())
    ctl = fs::path(e.meta["controller_file"].get<std::string>()).stem().string();
  f.title = fs::path(e.source).filename().string() + ": " + kind + (ctl.empty() ? "" : ", " + ctl);
  f.xlabel = "time t [s]";
  std::vector<double> marks;
  for (const auto& l : cm.loads) marks.push_back(l.first);

  const auto& qr = e.column("q_ref_m");
  const auto& q = e.column(cm.q_name);
  plot::Panel ps{"reference and stroke", "stroke q [mm]"};
  ps.series.push_back({"reference q*", t, plot::scaled(qr, 1e3), "#000000", 1.6, 1});
  ps.series.push_back({cm.q_name == "q_true_m" ? "stroke q (plant)" : "stroke q", t,
                       plot::scaled(q, 1e3), "#0072B2", 1.6});
  if (cm.q_name == "q_true_m" && e.has("q_m") && varies(e.column("q_m")))
    ps.series.push_back({"laser q_m", t, plot::scaled(e.column("q_m"), 1e3), "#56B4E9", 1.0, 2});
  if (!m.plateaus.empty())
    ps.notes.push_back("max e_r on plateaus " + fmt("%.3f %%", m.max_er_plateau * 100));
  for (const auto& s : m.sines)
    ps.notes.push_back(fmt("%.3g Hz: ", s.frequency_Hz) +
                       fmt("A_q/A_q* = %.3f, ", s.amplitude_ratio) +
                       fmt("lag %.1f°", s.phase_lag_deg));
  ps.vlines = marks;
  f.panels.push_back(ps);

  plot::Panel pe{"tracking error e = q* - q", "error e [µm]"};
  std::vector<double> err(n);
  for (std::size_t j = 0; j < n; ++j) err[j] = (qr[j] - q[j]) * 1e6;
  pe.series.push_back({"e", t, err, "#D55E00", 1.2});
  pe.notes.push_back(fmt("max |e| %.1f µm", m.max_abs_error_m * 1e6) +
                     fmt(", RMS %.1f µm", m.rms_error_m * 1e6));
  pe.vlines = marks;
  f.panels.push_back(pe);

  plot::Panel pv{"amplifier voltage", "voltage [kV]"};
  if (e.has("v_cmd_V"))
    pv.series.push_back(
        {"command v_cmd", t, plot::scaled(e.column("v_cmd_V"), 1e-3), "#E69F00", 1.6});
  pv.series.push_back({e.meta.contains("v_source") && e.meta["v_source"].is_string()
                           ? "v_V = " + e.meta["v_source"].get<std::string>()
                           : std::string("applied v_V"),
                       t, plot::scaled(e.column("v_V"), 1e-3), "#009E73", 1.2,
                       e.has("v_cmd_V") ? 1 : 0});
  if (e.has("v_monitor_V") && varies(e.column("v_monitor_V")))
    pv.series.push_back(
        {"monitor v_monitor", t, plot::scaled(e.column("v_monitor_V"), 1e-3), "#CC79A7", 1.0, 2});
  pv.notes.push_back(fmt("%.0f", m.v_min_V) + fmt(" .. %.0f V", m.v_max_V));
  pv.vlines = marks;
  pv.weight = 0.8;
  f.panels.push_back(pv);

  if (e.has("load_mass_kg") && varies(e.column("load_mass_kg"))) {
    plot::Panel pl{"load mass", "load [g]"};
    const auto g = plot::scaled(e.column("load_mass_kg"), 1e3);
    double gmax = 0;
    for (double x : g)
      if (std::isfinite(x)) gmax = std::max(gmax, x);
    pl.series.push_back({"load", t, g, "#CC79A7", 1.6});
    pl.ymin = 0;
    pl.ymax = 1.2 * gmax;
    for (const auto& l : m.loads)
      pl.notes.push_back(
          fmt("%.0f g", l.mass_kg * 1e3) + fmt(" at %.2f s: ", l.t_s) +
          fmt("peak %.0f µm", l.peak_deviation_m * 1e6) +
          (l.recovery_s >= 0 ? fmt(", recovered %.2f s", l.recovery_s) : ", not recovered"));
    pl.vlines = marks;
    pl.weight = 0.6;
    f.panels.push_back(pl);
  }
  return f;
}

plot::Figure bode_figure(const std::vector<SinePoint>& points) {
  std::map<std::string, std::vector<SinePoint>> by;
  for (const auto& p : points) by[p.controller].push_back(p);
  plot::Figure f;
  f.title =
      "Tracking of sine references: amplitude ratio and phase lag over frequency (Fig. 10 summary)";
  f.xlabel = "frequency f [Hz]";
  f.logx = true;
  f.panel_height_px = 300;
  plot::Panel pa{"amplitude ratio A_q / A_q*", "amplitude ratio [dB]"};
  plot::Panel pp{"phase lag of q behind q*", "phase lag [°]"};
  std::size_t k = 0;
  for (auto& [ctl, v] : by) {
    std::sort(v.begin(), v.end(), [](const SinePoint& a, const SinePoint& b) {
      return a.frequency_Hz < b.frequency_Hz;
    });
    plot::Series a{ctl.empty() ? "run" : ctl, {}, {}, plot::kPalette[(4 + k) % 7], 1.6, 0, true};
    plot::Series p = a;
    for (const auto& s : v) {
      a.x.push_back(s.frequency_Hz);
      a.y.push_back(20 * std::log10(std::max(s.amplitude_ratio, 1e-12)));
      p.x.push_back(s.frequency_Hz);
      p.y.push_back(s.phase_lag_deg);
    }
    pa.series.push_back(a);
    pp.series.push_back(p);
    ++k;
  }
  f.panels = {pa, pp};
  return f;
}

std::string plot_experiment_csv(const std::string& csv, const std::string& base,
                                const std::string& scenario) {
  const io::Experiment e = io::read_experiment(csv);
  const CsvMetrics m = csv_metrics(e, scenario);
  return plot::render(tracking_figure(e, m), base).png;
}

std::vector<std::string> write_identification_figures(
    const std::vector<identify::PreparedExperiment>& exps, const model::ModelParams& initial,
    const model::ModelParams& fitted, const std::string& prefix) {
  std::vector<std::string> out;
  identify::QuasiStaticOptions qo;
  for (std::size_t k = 0; k < exps.size(); ++k) {
    const auto& e = exps[k];
    plot::ComparisonData d;
    d.title =
        fs::path(e.source).filename().string() + fmt(": measured vs model, m = %.3f kg", e.mass_kg);
    d.t = e.t;
    d.v = e.v;
    d.q = e.q;
    d.i = e.i;
    d.q_valid = e.q_valid;
    for (const auto& [name, p] :
         {std::pair<const char*, const model::ModelParams*>{"initial", &initial},
          {"identified", &fitted}}) {
      const auto tr = identify::simulate_quasi_static(*p, e.mass_kg, e.t, e.v, qo);
      d.models.push_back({name, tr.q, tr.i});
    }
    const std::string base = prefix + std::to_string(k) + "_" + safe_file_part(e.source);
    out.push_back(plot::write_comparison(d, base).png);
  }
  return out;
}

}  // namespace hasel::cli

namespace hasel::cli {

plot::Figure experiment_figure(const io::Experiment& e) {
  plot::Figure f;
  f.title = fs::path(e.source).filename().string() + ": measured record";
  f.xlabel = "time t [s]";
  const auto& t = e.column("t_s");
  plot::Panel pq{"stroke", "stroke q [mm]"};
  pq.series.push_back({"laser q_m", t, plot::scaled(e.column("q_m"), 1e3), "#0072B2", 1.2});
  f.panels.push_back(pq);
  plot::Panel pi{"current", "current i [µA]"};
  pi.series.push_back({"i_A", t, plot::scaled(e.column("i_A"), 1e6), "#D55E00", 1.0});
  f.panels.push_back(pi);
  plot::Panel pv{"voltage", "voltage [kV]"};
  pv.series.push_back({"v_V", t, plot::scaled(e.column("v_V"), 1e-3), "#009E73", 1.2});
  if (e.has("v_monitor_V") && varies(e.column("v_monitor_V")))
    pv.series.push_back(
        {"monitor v_monitor", t, plot::scaled(e.column("v_monitor_V"), 1e-3), "#CC79A7", 1.0, 2});
  f.panels.push_back(pv);
  // Drop panels without a finite point (e.g. no current monitor) rather than failing.
  std::vector<plot::Panel> keep;
  for (auto& p : f.panels) {
    bool any = false;
    for (const auto& s : p.series)
      for (double y : s.y) any = any || std::isfinite(y);
    if (any) keep.push_back(std::move(p));
  }
  f.panels = std::move(keep);
  return f;
}

}  // namespace hasel::cli
