// common/plot: the renderer (layout, gaps, decimation, errors), the model-comparison layout
// and its CSV, the PNG reader.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>

#include "hasel/plot/comparison.hpp"
#include "hasel/plot/figure.hpp"
#include "hasel/plot/png_image.hpp"
#include "plot_support.hpp"

using namespace hasel::plot;
using hasel::plot::testing::expect_figure;
using hasel::plot::testing::TempDir;

namespace {

std::vector<double> linspace(double a, double b, std::size_t n) {
  std::vector<double> v(n);
  for (std::size_t i = 0; i < n; ++i) v[i] = a + (b - a) * i / (n - 1);
  return v;
}

}  // namespace

TEST(PlotFigure, TwoPanelsDrawEachSeriesInItsColour) {
  TempDir dir("two");
  const auto t = linspace(0, 2, 20000);  // decimated to kMaxPoints
  std::vector<double> s(t.size()), c(t.size());
  for (std::size_t i = 0; i < t.size(); ++i) {
    s[i] = std::sin(2 * M_PI * t[i]);
    c[i] = i > 5000 && i < 6000 ? NAN : std::cos(2 * M_PI * t[i]);  // a gap
  }
  Figure f;
  f.title = "sine & cosine <test>";  // XML-special characters in the title
  f.xlabel = "time t [s]";
  f.panels.push_back({"first", "y [1]", {{"sin", t, s, kPalette[4]}, {"cos", t, c, kPalette[5]}}});
  f.panels.push_back({"second", "z [mm]", {{"2 sin", t, scaled(s, 2), kPalette[3]}}});
  f.panels.back().vlines = {0.5, 1.5};
  const Rendered r = render(f, dir.path + "/fig");
  expect_figure(dir.path + "/fig", 1200, {kPalette[4], kPalette[5], kPalette[3]});
  const std::string svg = hasel::plot::testing::slurp(r.svg);
  EXPECT_NE(svg.find("sine &amp; cosine &lt;test"), std::string::npos) << "title escaped for XML";
  // The panels share the x axis: the bottom half holds the third colour only.
  const RgbImage img = read_png(r.png);
  EXPECT_LT(img.count_near(kPalette[3], 40, 0, 0, img.width, img.height / 2), 50u);
  EXPECT_GT(img.count_near(kPalette[3], 40, 0, img.height / 2, img.width, img.height), 300u);
}

TEST(PlotFigure, DecimationKeepsPeaksAndBoundsPoints) {
  const auto t = linspace(0, 1, 100000);
  std::vector<double> y(t.size(), 0.0);
  y[54321] = 5;  // one spike
  std::vector<double> xo, yo;
  decimate(t, y, 1000, xo, yo);
  EXPECT_LE(xo.size(), 1002u);
  double mx = 0;
  for (double v : yo) mx = std::max(mx, v);
  EXPECT_EQ(mx, 5.0);
}

TEST(PlotFigure, EmptyPanelOrMismatchedSeriesIsAnErrorNamingIt) {
  TempDir dir("bad");
  Figure f;
  f.title = "bad";
  f.panels.push_back({"p", "stroke [mm]", {{"s", {0, 1}, {NAN, NAN}}}});
  try {
    render(f, dir.path + "/x");
    FAIL() << "no error";
  } catch (const PlotError& e) {
    EXPECT_NE(std::string(e.what()).find("stroke [mm]"), std::string::npos) << e.what();
  }
  f.panels[0].series[0].y = {1};
  EXPECT_THROW(render(f, dir.path + "/x"), PlotError);
  EXPECT_THROW(render(Figure{}, dir.path + "/x"), PlotError);
  EXPECT_THROW(read_png(dir.path + "/missing.png"), PlotError);
}

TEST(PlotComparison, MeasuredNominalAugmentedAndResidualsRoundTripThroughCsv) {
  TempDir dir("cmp");
  ComparisonData d;
  d.title = "exp_1.csv (fitted)";
  d.t = linspace(0, 3, 3000);
  for (double t : d.t) {
    const double v = 3000 * (1 - std::cos(2 * M_PI * t)) / 2;
    d.v.push_back(v);
    d.q.push_back(1e-3 * v / 3000 + 2e-6 * std::sin(40 * t));
    d.i.push_back(1e-6 * std::sin(2 * M_PI * t));
  }
  d.q_valid.assign(d.t.size(), 1);
  d.q_valid[100] = 0;
  ModelCurves nom{"nominal", {}, {}}, aug{"augmented", {}, {}};
  for (std::size_t j = 0; j < d.t.size(); ++j) {
    nom.q.push_back(d.q[j] * 0.9);
    nom.i.push_back(d.i[j] * 0.8);
    aug.q.push_back(d.q[j] - 2e-6 * std::sin(40 * d.t[j]));
    aug.i.push_back(d.i[j] * 0.98);
  }
  d.models = {nom, aug};
  write_comparison(d, dir.path + "/cmp");
  expect_figure(dir.path + "/cmp", 1200, {"#000000", "#E69F00", "#0072B2", "#009E73"});
  const ComparisonData back = read_comparison_csv(dir.path + "/cmp.csv");
  EXPECT_EQ(back.title, d.title);
  ASSERT_EQ(back.t.size(), d.t.size());
  ASSERT_EQ(back.models.size(), 2u);
  EXPECT_EQ(back.models[1].name, "augmented");
  EXPECT_EQ(back.q_valid[100], 0);
  EXPECT_NEAR(back.models[0].q[1234], nom.q[1234], 1e-12);
}
