// The model-comparison layout shared by `hasel diagnose` and `hasel identify`: one experiment's
// measured stroke and current against one or two models (e.g. nominal and augmented, or the
// initial and the identified model), the residuals (measured - model) below each, and the
// voltage that drove the models. Panels: stroke [mm], stroke residual [um], current [uA],
// current residual [uA], voltage [V]. The series are also written as <base>.csv so the figure
// can be drawn again (`hasel plot <dir>`).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "hasel/plot/figure.hpp"

namespace hasel::plot {

struct ModelCurves {
  std::string name;          // "nominal", "augmented", "identified", ...
  std::vector<double> q, i;  // same length as ComparisonData::t (empty: not shown)
};

struct ComparisonData {
  std::string title;  // e.g. the experiment's file name and its role
  std::vector<double> t, v, q, i;
  std::vector<std::uint8_t> q_valid;  // empty: all valid
  std::vector<ModelCurves> models;
};

Figure comparison_figure(const ComparisonData& d);
// <base>.png, <base>.svg and <base>.csv.
Rendered write_comparison(const ComparisonData& d, const std::string& base);
// Reads a <base>.csv written by write_comparison (title in its first comment line); throws
// PlotError naming the file and line on a malformed one.
ComparisonData read_comparison_csv(const std::string& path);

}  // namespace hasel::plot
