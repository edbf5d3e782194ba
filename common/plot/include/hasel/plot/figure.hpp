// Figures as plain data, rendered by gnuplot (pngcairo + svg terminals) into <base>.png and
// <base>.svg. A figure is a column of panels sharing one x axis (aligned: fixed screen
// margins, the legend in the right margin so it never hides a curve or the title), each with
// its y label (with unit), grid, ticks, optional vertical markers and notes.
//
// Colours: the Okabe-Ito palette (colour-blind safe), kPalette[i]; series pick the next
// colour unless they name one. Long series are decimated to <= kMaxPoints per series keeping
// each bucket's min and max, so peaks survive. Non-finite values are gaps.
//
// Text is not "enhanced" (no gnuplot markup): labels and file names show as written, and the
// svg terminal escapes them for XML.
#pragma once

#include <array>
#include <cstddef>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace hasel::plot {

class PlotError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Okabe & Ito (2008): black, orange, sky blue, bluish green, blue, vermillion, reddish purple,
// yellow (last: weak on white).
inline constexpr std::array<const char*, 8> kPalette = {"#000000", "#E69F00", "#56B4E9", "#009E73",
                                                        "#0072B2", "#D55E00", "#CC79A7", "#F0E442"};
inline constexpr std::size_t kMaxPoints = 4000;

struct Series {
  std::string label{};
  std::vector<double> x{}, y{};
  std::string color{};  // "#RRGGBB"; "" = next palette colour
  double width = 1.5;   // line width [pt]
  int dash = 0;         // 0 solid, 1 dashed, 2 dotted, 3 dash-dot
  bool points = false;  // markers (with a line through them)
};

struct Panel {
  std::string title{};   // above the panel, left (may be empty)
  std::string ylabel{};  // with unit, e.g. "stroke q [mm]"
  std::vector<Series> series{};
  std::vector<double> vlines{};      // vertical markers at these x (dashed grey)
  std::vector<std::string> notes{};  // text above the panel, right-aligned
  bool logy = false;
  std::optional<double> ymin{}, ymax{};
  double weight = 1;  // relative height
};

struct Figure {
  std::string title;   // over the whole figure
  std::string xlabel;  // under the bottom panel, with unit
  bool logx = false;
  std::vector<Panel> panels;
  int width_px = 1200;
  int panel_height_px = 280;
};

struct Rendered {
  std::string png, svg;
};

// Writes <base>.png and <base>.svg (base = path without extension; its folder must exist).
// Throws PlotError naming the figure when it has no panel or no finite point, or when gnuplot
// fails (with its message). gnuplot is run from PATH, or $HASEL_GNUPLOT.
Rendered render(const Figure& fig, const std::string& base);

// The gnuplot script render() runs for one terminal ("pngcairo" or "svg"), data in data_file.
std::string gnuplot_script(const Figure& fig, const std::string& terminal,
                           const std::string& output, const std::string& data_file);

// min/max decimation to at most max_points (pairs of x, y); non-finite y kept as gaps.
void decimate(const std::vector<double>& x, const std::vector<double>& y, std::size_t max_points,
              std::vector<double>& xo, std::vector<double>& yo);

// Scales a vector (unit conversion for display, e.g. m -> mm).
std::vector<double> scaled(const std::vector<double>& v, double k);

}  // namespace hasel::plot
