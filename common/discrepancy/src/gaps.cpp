// Records with gaps: short ones filled (and masked by the diagnosis), long ones split (gaps.hpp).
#include "hasel/discrepancy/gaps.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>

#include "hasel/identify/experiment_data.hpp"

namespace hasel::discrepancy {
namespace {

double median(std::vector<double> x) {
  if (x.empty()) return 0.0;
  const auto mid = x.begin() + static_cast<long>(x.size() / 2);
  std::nth_element(x.begin(), mid, x.end());
  return *mid;
}

std::string row_text(std::size_t k) {
  return "data row " + std::to_string(k + 1) + " (line " + std::to_string(k + 2) + ")";
}

}  // namespace

GapRepair repair_gaps(const io::Experiment& e, const GapOptions& opt) {
  const std::string src = e.source.empty() ? std::string("(experiment)") : e.source;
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

  auto start_segment = [&] {
    io::Experiment s;
    s.columns = e.columns;
    s.meta = e.meta;
    s.values.assign(e.columns.size(), {});
    out.segments.push_back(std::move(s));
    out.filled.emplace_back();
  };
  auto push_row = [&](std::size_t k) {
    auto& s = out.segments.back();
    for (std::size_t c = 0; c < e.columns.size(); ++c) s.values[c].push_back(e.values[c][k]);
  };
  start_segment();
  push_row(0);
  for (std::size_t k = 1; k < n; ++k) {
    const double d = t[k] - t[k - 1];
    if (!(dt > 0) || !std::isfinite(d) || std::abs(d - dt) <= 0.01 * dt + 1e-12) {
      push_row(k);
      continue;
    }
    const double m = d / dt;
    const long whole = std::lround(m);
    if (whole < 2 || std::abs(d - static_cast<double>(whole) * dt) > 0.01 * dt + 1e-12) {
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
    // A long gap: a new segment, which must start in a steady hold: V the same on both sides of
    // the gap (the record resumes in the hold it left, the actuator settled in it) and steady
    // for steady_s after it.
    std::size_t j = k;
    const double tol = opt.steady_fraction * vmax;
    bool steady = std::abs(v[k] - v[k - 1]) <= tol;
    while (j < n && t[j] - t[k] <= opt.steady_s) {
      if (std::isfinite(v[j]) && std::abs(v[j] - v[k]) > tol) steady = false;
      ++j;
    }
    if (!steady || t[std::min(j, n - 1)] - t[k] < opt.steady_s) {
      char b[300];
      std::snprintf(b, sizeof b,
                    "a gap of %.4g s (%ld rows missing, more than --max-gap %d) before %s, where "
                    "the voltage is not in a steady hold: the record cannot be resumed from "
                    "there; cut it with --t-begin / --t-end or raise --max-gap",
                    d, missing, opt.max_fill_rows, row_text(k).c_str());
      throw identify::DataError(src + ": " + b);
    }
    ++out.gaps_split;
    start_segment();
    push_row(k);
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
  return out;
}

}  // namespace hasel::discrepancy
