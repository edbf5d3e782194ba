#include "hasel/plot/comparison.hpp"

#include <cmath>
#include <cstdio>
#include <fstream>
#include <sstream>

namespace hasel::plot {

namespace {

// Measured in black, then the models in orange, blue, vermillion (distinct, colour-blind safe).
constexpr const char* kModelColors[] = {"#E69F00", "#0072B2", "#D55E00", "#009E73"};
constexpr int kModelDash[] = {0, 1, 3, 2};

bool any_finite(const std::vector<double>& v) {
  for (double x : v)
    if (std::isfinite(x)) return true;
  return false;
}

}  // namespace

Figure comparison_figure(const ComparisonData& d) {
  const std::size_t n = d.t.size();
  const auto valid = [&](std::size_t j) { return d.q_valid.empty() || d.q_valid[j]; };
  Figure f;
  f.title = d.title;
  f.xlabel = "time t [s]";
  f.panel_height_px = 200;
  Panel pq{"stroke: measured and models", "stroke q [mm]"};
  Panel rq{"stroke residual (measured - model)", "q residual [µm]"};
  Panel pi{"current: measured and models", "current i [µA]"};
  Panel ri{"current residual (measured - model)", "i residual [µA]"};
  std::vector<double> qm(n);
  for (std::size_t j = 0; j < n; ++j) qm[j] = valid(j) && j < d.q.size() ? d.q[j] * 1e3 : NAN;
  pq.series.push_back({"measured", d.t, qm, "#000000", 1.2});
  if (d.i.size() == n) pi.series.push_back({"measured", d.t, scaled(d.i, 1e6), "#000000", 1.2});
  for (std::size_t m = 0; m < d.models.size(); ++m) {
    const ModelCurves& c = d.models[m];
    const std::string col = kModelColors[m % 4];
    const int dash = kModelDash[m % 4];
    // Later models drawn thinner over the earlier ones, dashed: both stay visible.
    const double w = m == 0 ? 2.2 : 1.4;
    if (c.q.size() == n) {
      pq.series.push_back({c.name, d.t, scaled(c.q, 1e3), col, w, dash});
      std::vector<double> r(n);
      for (std::size_t j = 0; j < n; ++j)
        r[j] = valid(j) && j < d.q.size() ? (d.q[j] - c.q[j]) * 1e6 : NAN;
      rq.series.push_back({c.name, d.t, r, col, w, dash});
    }
    if (c.i.size() == n && d.i.size() == n) {
      pi.series.push_back({c.name, d.t, scaled(c.i, 1e6), col, w, dash});
      std::vector<double> r(n);
      for (std::size_t j = 0; j < n; ++j) r[j] = (d.i[j] - c.i[j]) * 1e6;
      ri.series.push_back({c.name, d.t, r, col, w, dash});
    }
  }
  const auto keep = [&](Panel& p) {
    bool any = false;
    for (const auto& s : p.series) any = any || any_finite(s.y);
    if (any) f.panels.push_back(std::move(p));
  };
  keep(pq);
  keep(rq);
  keep(pi);
  keep(ri);
  if (d.v.size() == n) {
    Panel pv{"applied voltage", "voltage V [kV]"};
    pv.series.push_back({"V", d.t, scaled(d.v, 1e-3), "#009E73", 1.2});
    pv.weight = 0.7;
    keep(pv);
  }
  return f;
}

Rendered write_comparison(const ComparisonData& d, const std::string& base) {
  {
    std::ofstream c(base + ".csv");
    std::string title = d.title;
    for (char& ch : title)
      if (ch == '\n') ch = ' ';
    c << "# " << title << "\n";
    c << "t_s,v_V,q_m,q_valid,i_A";
    for (const auto& m : d.models) c << ",q_" << m.name << "_m,i_" << m.name << "_A";
    c << "\n";
    char b[32];
    const auto put = [&](const std::vector<double>& v, std::size_t j) {
      if (j < v.size()) {
        std::snprintf(b, sizeof b, "%.9g", v[j]);
        c << b;
      } else {
        c << "nan";
      }
    };
    for (std::size_t j = 0; j < d.t.size(); ++j) {
      put(d.t, j);
      c << ",";
      put(d.v, j);
      c << ",";
      put(d.q, j);
      c << "," << (d.q_valid.empty() || d.q_valid[j] ? 1 : 0) << ",";
      put(d.i, j);
      for (const auto& m : d.models) {
        c << ",";
        put(m.q, j);
        c << ",";
        put(m.i, j);
      }
      c << "\n";
    }
    if (!c) throw PlotError(base + ".csv: cannot write");
  }
  return render(comparison_figure(d), base);
}

ComparisonData read_comparison_csv(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw PlotError(path + ": cannot open");
  ComparisonData d;
  std::string line;
  std::getline(in, line);
  if (line.rfind("# ", 0) != 0) throw PlotError(path + ":1: expected '# <title>'");
  d.title = line.substr(2);
  std::getline(in, line);
  std::vector<std::string> cols;
  {
    std::stringstream ss(line);
    std::string c;
    while (std::getline(ss, c, ',')) cols.push_back(c);
  }
  if (cols.size() < 5 || cols[0] != "t_s" || cols[2] != "q_m" || cols[3] != "q_valid" ||
      (cols.size() - 5) % 2)
    throw PlotError(
        path + ":2: not a comparison header (t_s,v_V,q_m,q_valid,i_A,q_<model>_m,i_<model>_A...)");
  for (std::size_t k = 5; k < cols.size(); k += 2) {
    const std::string& c = cols[k];
    if (c.size() < 5 || c.rfind("q_", 0) != 0 || c.substr(c.size() - 2) != "_m")
      throw PlotError(path + ":2: column '" + c + "' is not q_<model>_m");
    d.models.push_back({c.substr(2, c.size() - 4), {}, {}});
  }
  std::size_t lineno = 2;
  while (std::getline(in, line)) {
    ++lineno;
    if (line.empty()) continue;
    std::vector<double> v;
    std::stringstream ss(line);
    std::string cell;
    while (std::getline(ss, cell, ',')) {
      char* end = nullptr;
      const double x = std::strtod(cell.c_str(), &end);
      if (end == cell.c_str())
        throw PlotError(path + ":" + std::to_string(lineno) + ": '" + cell + "' is not a number");
      v.push_back(x);
    }
    if (v.size() != cols.size())
      throw PlotError(path + ":" + std::to_string(lineno) + ": " + std::to_string(v.size()) +
                      " cells, " + std::to_string(cols.size()) + " expected");
    d.t.push_back(v[0]);
    d.v.push_back(v[1]);
    d.q.push_back(v[2]);
    d.q_valid.push_back(v[3] != 0);
    d.i.push_back(v[4]);
    for (std::size_t m = 0; m < d.models.size(); ++m) {
      d.models[m].q.push_back(v[5 + 2 * m]);
      d.models[m].i.push_back(v[6 + 2 * m]);
    }
  }
  return d;
}

}  // namespace hasel::plot
