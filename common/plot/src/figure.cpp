#include "hasel/plot/figure.hpp"

#include <fcntl.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

extern char** environ;

namespace hasel::plot {
namespace fs = std::filesystem;

namespace {

// A gnuplot single-quoted string: no escapes but '' for a quote.
std::string gp_quote(const std::string& s) {
  std::string out = "'";
  for (char c : s) {
    if (c == '\'')
      out += "''";
    else if (c == '\n')
      out += ' ';
    else
      out += c;
  }
  return out + "'";
}

std::string num(double v) {
  char b[40];
  std::snprintf(b, sizeof b, "%.10g", v);
  return b;
}

std::string dash_of(int d) {
  switch (d) {
    case 1:
      return "2";
    case 2:
      return "3";
    case 3:
      return "4";
    default:
      return "1";
  }
}

bool has_finite(const Series& s) {
  const std::size_t n = std::min(s.x.size(), s.y.size());
  for (std::size_t i = 0; i < n; ++i)
    if (std::isfinite(s.x[i]) && std::isfinite(s.y[i])) return true;
  return false;
}

// Layout in pixels -> screen fractions.
struct Layout {
  double height_px = 0;
  std::vector<double> top, bottom;  // screen fractions per panel
  double left = 0, right = 0;       // screen fractions
};

constexpr double kTitlePx = 44, kGapPx = 34, kBottomPx = 62, kLeftPx = 88, kKeyPx = 210;

Layout layout_of(const Figure& f) {
  Layout L;
  double weights = 0;
  for (const auto& p : f.panels) weights += p.weight > 0 ? p.weight : 1;
  const double plot_px = weights * f.panel_height_px;
  const double n = static_cast<double>(f.panels.size());
  L.height_px = (f.title.empty() ? 12 : kTitlePx) + n * kGapPx + plot_px + kBottomPx;
  double y = L.height_px - (f.title.empty() ? 12 : kTitlePx);
  for (const auto& p : f.panels) {
    y -= kGapPx;
    L.top.push_back(y / L.height_px);
    y -= (p.weight > 0 ? p.weight : 1) * f.panel_height_px;
    L.bottom.push_back(y / L.height_px);
  }
  L.left = kLeftPx / f.width_px;
  L.right = 1 - kKeyPx / f.width_px;
  return L;
}

void x_range(const Figure& f, double& lo, double& hi, bool& points_only) {
  lo = INFINITY;
  hi = -INFINITY;
  points_only = true;
  for (const auto& p : f.panels)
    for (const auto& s : p.series) {
      if (!s.points) points_only = false;
      for (std::size_t i = 0; i < std::min(s.x.size(), s.y.size()); ++i)
        if (std::isfinite(s.x[i]) && std::isfinite(s.y[i]) && (!f.logx || s.x[i] > 0)) {
          lo = std::min(lo, s.x[i]);
          hi = std::max(hi, s.x[i]);
        }
    }
}

std::string validate(const Figure& f) {
  const std::string name = f.title.empty() ? "figure" : "figure '" + f.title + "'";
  if (f.panels.empty()) return name + ": no panel";
  if (f.width_px < 200 || f.panel_height_px < 60) return name + ": size too small";
  for (const auto& p : f.panels) {
    bool any = false;
    for (const auto& s : p.series) {
      if (s.x.size() != s.y.size())
        return name + ", panel '" + p.ylabel + "', series '" + s.label +
               "': " + std::to_string(s.x.size()) + " x values for " + std::to_string(s.y.size()) +
               " y values";
      any = any || has_finite(s);
    }
    if (!any) return name + ", panel '" + p.ylabel + "': no finite point to draw";
  }
  return "";
}

// Runs `gnuplot script`; throws with its output on failure.
void run_gnuplot(const std::string& script, const std::string& log) {
  const char* env = std::getenv("HASEL_GNUPLOT");
  const std::string exe = env && *env ? env : "gnuplot";
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 1, log.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_adddup2(&fa, 1, 2);
  posix_spawn_file_actions_addopen(&fa, 0, "/dev/null", O_RDONLY, 0);
  std::vector<char*> argv{const_cast<char*>(exe.c_str()), const_cast<char*>(script.c_str()),
                          nullptr};
  pid_t pid = 0;
  const int rc = posix_spawnp(&pid, exe.c_str(), &fa, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&fa);
  if (rc != 0)
    throw PlotError(exe + ": cannot start gnuplot (" + std::string(std::strerror(rc)) +
                    "); install gnuplot-nox or set HASEL_GNUPLOT");
  int st = 0;
  while (waitpid(pid, &st, 0) < 0 && errno == EINTR) {
  }
  if (!WIFEXITED(st) || WEXITSTATUS(st) != 0) {
    std::ifstream in(log);
    std::stringstream ss;
    ss << in.rdbuf();
    throw PlotError("gnuplot failed on " + script + ": " + ss.str());
  }
}

}  // namespace

std::vector<double> scaled(const std::vector<double>& v, double k) {
  std::vector<double> out(v.size());
  for (std::size_t i = 0; i < v.size(); ++i) out[i] = v[i] * k;
  return out;
}

void decimate(const std::vector<double>& x, const std::vector<double>& y, std::size_t max_points,
              std::vector<double>& xo, std::vector<double>& yo) {
  xo.clear();
  yo.clear();
  const std::size_t n = std::min(x.size(), y.size());
  const auto ok = [&](std::size_t i) { return std::isfinite(x[i]) && std::isfinite(y[i]); };
  if (n <= max_points || max_points < 4) {
    for (std::size_t i = 0; i < n; ++i) {
      xo.push_back(x[i]);
      yo.push_back(ok(i) ? y[i] : NAN);
    }
    return;
  }
  const std::size_t stride = (n + max_points / 2 - 1) / (max_points / 2);
  for (std::size_t a = 0; a < n; a += stride) {
    const std::size_t b = std::min(n, a + stride);
    std::size_t imin = b, imax = b;
    bool gap = false;
    for (std::size_t j = a; j < b; ++j) {
      if (!ok(j)) {
        gap = true;
        continue;
      }
      if (imin == b || y[j] < y[imin]) imin = j;
      if (imax == b || y[j] > y[imax]) imax = j;
    }
    if (imin != b) {
      const std::size_t i0 = std::min(imin, imax), i1 = std::max(imin, imax);
      xo.push_back(x[i0]);
      yo.push_back(y[i0]);
      if (i1 != i0) {
        xo.push_back(x[i1]);
        yo.push_back(y[i1]);
      }
    }
    if (gap) {
      xo.push_back(x[a]);
      yo.push_back(NAN);
    }
  }
}

std::string gnuplot_script(const Figure& f, const std::string& terminal, const std::string& output,
                           const std::string& data_file) {
  const Layout L = layout_of(f);
  const int H = static_cast<int>(std::lround(L.height_px));
  std::ostringstream g;
  g << "reset\n";
  if (terminal == "svg") {
    g << "set terminal svg size " << f.width_px << "," << H
      << " dynamic noenhanced font 'DejaVu Sans,12' background '#ffffff'\n";
  } else {
    g << "set terminal pngcairo size " << f.width_px << "," << H
      << " noenhanced font 'DejaVu Sans,10' background '#ffffff'\n";
  }
  g << "set output " << gp_quote(output) << "\n";
  g << "set encoding utf8\nset datafile missing 'NaN'\nset border lw 1 lc rgb '#444444'\n"
       "set grid xtics ytics mxtics mytics lc rgb '#e4e4e4' lw 1 dt 1, lc rgb '#f2f2f2' lw 1 dt 1\n"
       "set tics out nomirror\nset mxtics\nset mytics\nset format y '%g'\nset format x '%g'\n";
  double xlo, xhi;
  bool points_only;
  x_range(f, xlo, xhi, points_only);
  if (f.logx) {
    g << "set logscale x\n";
    if (points_only) {
      xlo /= 1.25;
      xhi *= 1.25;
    }
    // 1-2-5 ticks per decade (gnuplot labels only the decades, often none in a short range).
    std::string tics;
    for (double dec = std::pow(10.0, std::floor(std::log10(xlo))); dec <= xhi; dec *= 10)
      for (double m : {1.0, 2.0, 5.0})
        if (m * dec >= xlo && m * dec <= xhi) tics += (tics.empty() ? "" : ", ") + num(m * dec);
    if (!tics.empty()) g << "set xtics (" << tics << ")\n";
  } else if (points_only || !(xhi > xlo)) {
    const double pad = xhi > xlo ? 0.05 * (xhi - xlo) : std::max(1.0, std::fabs(xlo) * 0.1);
    xlo -= pad;
    xhi += pad;
  }
  g << "set xrange [" << num(xlo) << ":" << num(xhi) << "]\n";
  g << "set lmargin at screen " << num(L.left) << "\nset rmargin at screen " << num(L.right)
    << "\n";
  g << "set multiplot";
  if (!f.title.empty()) g << " title " << gp_quote(f.title) << " font ',13'";
  g << "\n";
  int block = 0;
  std::size_t color_index = 0;
  for (std::size_t k = 0; k < f.panels.size(); ++k) {
    const Panel& p = f.panels[k];
    const bool last = k + 1 == f.panels.size();
    g << "set tmargin at screen " << num(L.top[k]) << "\nset bmargin at screen " << num(L.bottom[k])
      << "\n";
    g << "unset label\nunset arrow\n";
    g << "set ylabel " << gp_quote(p.ylabel) << "\n";
    if (last)
      g << "set xlabel " << gp_quote(f.xlabel) << "\nset format x '%g'\n";
    else
      g << "unset xlabel\nset format x ''\n";
    if (p.logy)
      g << "set logscale y\n";
    else
      g << "unset logscale y\n";
    g << "set yrange [" << (p.ymin ? num(*p.ymin) : "*") << ":" << (p.ymax ? num(*p.ymax) : "*")
      << "]\n";
    if (!p.title.empty())
      g << "set label 1 " << gp_quote(p.title)
        << " at graph 0, graph 1 offset 0,0.9 left font ',11'\n";
    if (!p.notes.empty()) {
      std::string notes;
      for (const auto& n : p.notes) notes += (notes.empty() ? "" : "   ") + n;
      g << "set label 2 " << gp_quote(notes)
        << " at graph 1, graph 1 offset 0,0.9 right font ',10'\n";
    }
    for (double x : p.vlines)
      if (std::isfinite(x))
        g << "set arrow from " << num(x) << ", graph 0 to " << num(x)
          << ", graph 1 nohead back dt 2 lw 1 lc rgb '#999999'\n";
    const double key_top = L.top[k];
    g << "set key at screen " << num(L.right + 12.0 / f.width_px) << ", screen " << num(key_top)
      << " left top Left reverse samplen 2.5 spacing 1.1 width 1 noopaque nobox\n";
    std::string plot;
    for (const Series& s : p.series) {
      if (!has_finite(s)) {
        ++block;
        continue;
      }
      std::string color = s.color;
      if (color.empty()) color = kPalette[color_index++ % kPalette.size()];
      plot += (plot.empty() ? "plot " : ", ") + gp_quote(data_file) + " index " +
              std::to_string(block) + " using 1:2 with " +
              (s.points ? "linespoints pt 7 ps 1.1" : "lines") + " lw " + num(s.width) + " dt " +
              dash_of(s.dash) + " lc rgb " + gp_quote(color) + " title " + gp_quote(s.label);
      ++block;
    }
    g << plot << "\n";
  }
  g << "unset multiplot\nset output\n";
  return g.str();
}

Rendered render(const Figure& f, const std::string& base) {
  if (const std::string e = validate(f); !e.empty()) throw PlotError(e + " (" + base + ")");
  const fs::path out_dir = fs::path(base).parent_path();
  if (!out_dir.empty() && !fs::is_directory(out_dir))
    throw PlotError(base + ": folder " + out_dir.string() + " does not exist");
  std::string tmpl = (fs::temp_directory_path() / "hasel-plot-XXXXXX").string();
  if (!mkdtemp(tmpl.data())) throw PlotError("cannot create a temporary folder for " + base);
  const fs::path tmp = tmpl;
  struct Cleanup {
    fs::path p;
    ~Cleanup() {
      std::error_code ec;
      fs::remove_all(p, ec);
    }
  } cleanup{tmp};
  const std::string data = (tmp / "data.txt").string();
  {
    std::ofstream d(data);
    std::vector<double> xo, yo;
    for (const Panel& p : f.panels)
      for (const Series& s : p.series) {
        decimate(s.x, s.y, kMaxPoints, xo, yo);
        bool gap = false;
        for (std::size_t i = 0; i < xo.size(); ++i) {
          const bool ok = std::isfinite(xo[i]) && std::isfinite(yo[i]) && (!p.logy || yo[i] > 0) &&
                          (!f.logx || xo[i] > 0);
          if (ok) {
            d << num(xo[i]) << " " << num(yo[i]) << "\n";
            gap = false;
          } else if (!gap) {
            d << "\n";  // one blank line: the line is broken here
            gap = true;
          }
        }
        d << "\n\n";  // two blank lines: next index block
      }
    if (!d) throw PlotError(data + ": cannot write plot data");
  }
  Rendered r{base + ".png", base + ".svg"};
  const std::string script = (tmp / "plot.gp").string();
  std::ofstream(script) << gnuplot_script(f, "pngcairo", r.png, data)
                        << gnuplot_script(f, "svg", r.svg, data);
  run_gnuplot(script, (tmp / "gnuplot.log").string());
  for (const auto& p : {r.png, r.svg})
    if (!fs::exists(p) || fs::file_size(p) == 0) throw PlotError(p + ": gnuplot wrote no file");
  return r;
}

}  // namespace hasel::plot
