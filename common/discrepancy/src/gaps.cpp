// Records with gaps: short ones filled (and masked by the diagnosis), long ones split (gaps.hpp).
#include "hasel/discrepancy/gaps.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <string>

#include "hasel/identify/experiment_data.hpp"

namespace hasel::discrepancy {
namespace {

using identify::median;
using identify::same_interval;

/// The rows of `e` with t_s in [t_begin, t_end) (all when t_end <= t_begin); `first`: the
/// index of the first kept row in `e`.
io::Experiment window(const io::Experiment& e, double t_begin, double t_end, std::size_t& first) {
  first = 0;
  if (!(t_end > t_begin) || !e.has("t_s")) return e;
  const auto& t = e.column("t_s");
  std::size_t b = 0, en = t.size();
  while (b < en && t[b] < t_begin) ++b;
  std::size_t k = b;
  while (k < en && t[k] < t_end) ++k;
  en = k;
  first = b;
  io::Experiment out = e;
  for (auto& c : out.values)
    c.assign(c.begin() + static_cast<std::ptrdiff_t>(b),
             c.begin() + static_cast<std::ptrdiff_t>(en));
  return out;
}

/// The segment's sidecar: the load mass at its first row (time t0, row k of e) and only the
/// load changes after it.
void segment_load(const io::Experiment& e, std::size_t k, double t0, nlohmann::json& meta) {
  if (e.has("load_mass_kg")) {
    const double m = e.column("load_mass_kg")[k];
    if (std::isfinite(m)) meta["load_mass_kg"] = m;
    return;
  }
  if (!meta.contains("load_changes") || !meta["load_changes"].is_array()) return;
  nlohmann::json later = nlohmann::json::array();
  for (const auto& l : meta["load_changes"]) {
    if (l.contains("t_s") && l["t_s"].is_number() && l["t_s"].get<double>() <= t0) {
      if (l.contains("load_mass_kg")) meta["load_mass_kg"] = l["load_mass_kg"];
    } else {
      later.push_back(l);
    }
  }
  meta["load_changes"] = later;
}

std::string row_text(std::size_t k) {
  return "data row " + std::to_string(k + 1) + " (line " + std::to_string(k + 2) + ")";
}

}  // namespace

GapRepair repair_gaps(const io::Experiment& record, const GapOptions& opt) {
  const std::string src = record.source.empty() ? std::string("(experiment)") : record.source;
  std::size_t row0 = 0;  // the window's first row in the record (for the messages' row numbers)
  const io::Experiment e = window(record, opt.t_begin_s, opt.t_end_s, row0);
  GapRepair out;
  if (!e.has("t_s") || !e.has("v_V") || e.rows() < 3) {
    out.segments.push_back(e);
    out.filled.emplace_back();
    return out;
  }
  const auto& t = e.column("t_s");
  const auto& v = e.column("v_V");
  const std::size_t n = t.size();
  std::vector<double> dts;
  dts.reserve(n);
  for (std::size_t k = 1; k < n; ++k) dts.push_back(t[k] - t[k - 1]);
  const double dt = median(dts);
  out.median_dt_s = dt;
  double vmax = 0;
  for (double x : v)
    if (std::isfinite(x)) vmax = std::max(vmax, std::abs(x));
  const auto load_col = std::find(e.columns.begin(), e.columns.end(), "load_mass_kg");
  const std::size_t hold_col = static_cast<std::size_t>(load_col - e.columns.begin());

  auto start_segment = [&](std::size_t k) {
    io::Experiment s;
    s.columns = e.columns;
    s.meta = e.meta;
    segment_load(e, k, t[k], s.meta);
    s.values.assign(e.columns.size(), {});
    out.segments.push_back(std::move(s));
    out.filled.emplace_back();
  };
  auto push_row = [&](std::size_t k) {
    auto& s = out.segments.back();
    for (std::size_t c = 0; c < e.columns.size(); ++c) s.values[c].push_back(e.values[c][k]);
  };
  start_segment(0);
  push_row(0);
  for (std::size_t k = 1; k < n; ++k) {
    const double d = t[k] - t[k - 1];
    if (!(dt > 0) || !std::isfinite(d) || same_interval(d, dt)) {
      push_row(k);
      continue;
    }
    const double m = d / dt;
    const long whole = std::lround(m);
    if (whole < 2 || !same_interval(d, static_cast<double>(whole) * dt)) {
      push_row(k);  // not a lost-rows gap: prepare_experiment refuses it with the row
      continue;
    }
    const long missing = whole - 1;
    if (missing <= opt.max_fill_rows) {
      auto& s = out.segments.back();
      for (long j = 1; j <= missing; ++j) {
        const double w = static_cast<double>(j) / static_cast<double>(whole);
        for (std::size_t c = 0; c < e.columns.size(); ++c) {
          const double a = e.values[c][k - 1], b = e.values[c][k];
          s.values[c].push_back(c == hold_col ? a : a + w * (b - a));
        }
      }
      out.filled.back().emplace_back(t[k - 1], t[k]);
      ++out.gaps_filled;
      out.rows_filled += static_cast<std::size_t>(missing);
      push_row(k);
      continue;
    }
    // A long gap: a new segment, which must start in a steady hold: V steady for steady_s
    // before the gap (the actuator settled in it), the same after it (the record resumes the
    // hold it left) and steady for steady_s after it.
    const double tol = opt.steady_fraction * vmax;
    bool steady = std::abs(v[k] - v[k - 1]) <= tol;
    std::size_t j = k;
    while (j < n && t[j] - t[k] <= opt.steady_s) {
      if (std::isfinite(v[j]) && std::abs(v[j] - v[k]) > tol) steady = false;
      ++j;
    }
    steady = steady && t[std::min(j, n - 1)] - t[k] >= opt.steady_s;
    std::size_t i = k - 1;
    while (i > 0 && t[k - 1] - t[i] < opt.steady_s) {
      --i;
      if (std::isfinite(v[i]) && std::abs(v[i] - v[k - 1]) > tol) steady = false;
    }
    steady = steady && t[k - 1] - t[i] >= opt.steady_s;
    if (!steady) {
      char b[300];
      std::snprintf(b, sizeof b,
                    "a gap of %.4g s (%ld rows missing, more than --max-gap %d) before %s, where "
                    "the voltage is not in a steady hold: the record cannot be resumed from "
                    "there; cut it with --t-begin / --t-end or raise --max-gap",
                    d, missing, opt.max_fill_rows, row_text(row0 + k).c_str());
      throw identify::DataError(src + ": " + b);
    }
    ++out.gaps_split;
    start_segment(k);
    push_row(k);
  }
  // Segments too short to diagnose go (the longest stays: prepare_experiment then names its
  // size), with a note.
  std::string dropped;
  if (out.segments.size() > 1) {
    std::size_t longest = 0;
    for (std::size_t s = 1; s < out.segments.size(); ++s)
      if (out.segments[s].rows() > out.segments[longest].rows()) longest = s;
    for (std::size_t s = out.segments.size(); s-- > 0;) {
      if (s == longest || out.segments[s].rows() >= opt.min_segment_rows) continue;
      const auto& ts = out.segments[s].column("t_s");
      char b[160];
      std::snprintf(b, sizeof b, "%s%.6g-%.6g s (%zu rows)", dropped.empty() ? "" : ", ",
                    ts.front(), ts.back(), out.segments[s].rows());
      dropped = b + dropped;
      out.segments.erase(out.segments.begin() + static_cast<std::ptrdiff_t>(s));
      out.filled.erase(out.filled.begin() + static_cast<std::ptrdiff_t>(s));
      ++out.segments_dropped;
    }
  }
  if (out.segments.size() == 1) {
    out.segments[0].source = src;
  } else {
    for (std::size_t s = 0; s < out.segments.size(); ++s) {
      const auto& ts = out.segments[s].values[static_cast<std::size_t>(
          std::find(e.columns.begin(), e.columns.end(), "t_s") - e.columns.begin())];
      char b[120];
      std::snprintf(b, sizeof b, " [%.6g-%.6g s]", ts.front(), ts.back());
      out.segments[s].source = src + b;
    }
  }
  char b[400];
  if (out.gaps_filled) {
    std::snprintf(
        b, sizeof b,
        "%s: %zu rows missing in %zu gaps of <= %d rows filled by linear interpolation "
        "(%.2f %% of the rows; their q and i samples are masked from the fit and the "
        "tests)",
        src.c_str(), out.rows_filled, out.gaps_filled, opt.max_fill_rows,
        100.0 * static_cast<double>(out.rows_filled) / static_cast<double>(n + out.rows_filled));
    out.note = b;
  }
  if (out.gaps_split) {
    std::snprintf(b, sizeof b,
                  "%s%zu gaps of more than %d rows split %s into %zu evenly sampled segments, "
                  "each simulated from the static equilibrium at its first (steady) voltage",
                  out.note.empty() ? "" : "; ", out.gaps_split, opt.max_fill_rows,
                  out.note.empty() ? src.c_str() : "it", out.segments.size());
    out.note += b;
  }
  if (out.segments_dropped) {
    out.note += (out.note.empty() ? src + ": " : std::string("; ")) + "segments shorter than " +
                std::to_string(opt.min_segment_rows) + " rows left out: " + dropped;
  }
  return out;
}

}  // namespace hasel::discrepancy
