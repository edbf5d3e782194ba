// The figures of `hasel plot` (tools/hasel/plot_figures.*) on short in-process closed-loop runs
// of the paper's scenarios: each is rendered through the command line, then read back.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>

#include "hasel/control/config_files.hpp"
#include "hasel/identify/experiment_data.hpp"
#include "hasel/io/experiment_csv.hpp"
#include "hasel/model/model_file.hpp"
#include "hasel/plot/comparison.hpp"
#include "hasel/plot/png_image.hpp"
#include "plot_figures.hpp"
#include "plot_support.hpp"

namespace fs = std::filesystem;
using namespace hasel;
using plot::testing::expect_figure;
using plot::testing::TempDir;

namespace {

const std::string kSrc = HASEL_SOURCE_DIR;

// Runs a scenario's first `duration` seconds in process with one controller; writes the CSV.
std::string run_scenario(const std::string& scenario, const std::string& controller,
                         double duration, const std::string& csv) {
  const auto sf = control::load_scenario_file(kSrc + "/deploy/scenarios/" + scenario);
  const auto cf = control::load_controller_file(kSrc + "/deploy/controllers/" + controller);
  auto cfg = control::with_controller(sf.config, cf);
  cfg.duration_s = duration;
  const auto r = control::run_closed_loop(cfg);
  EXPECT_FALSE(r.failed) << r.error;
  auto e = control::to_experiment(r, cfg);
  e.meta["scenario"] = kSrc + "/deploy/scenarios/" + scenario;
  e.meta["controller_file"] = kSrc + "/deploy/controllers/" + controller;
  io::write_experiment(e, csv);
  return csv;
}

std::string hasel_plot(const std::string& args, const std::string& log) {
  const std::string cmd = std::string(HASEL_CLI_EXE) + " plot " + args + " > " + log + " 2>&1";
  const int rc = std::system(cmd.c_str());
  const std::string out = plot::testing::slurp(log);
  EXPECT_EQ(rc, 0) << cmd << "\n" << out;
  return out;
}

}  // namespace

TEST(PlotFigures, Fig8LayoutReferenceStrokeErrorVoltage) {
  TempDir dir("fig8");
  const std::string csv =
      run_scenario("fig8_ramps.json", "ida_pbc_ia.json", 2.0, dir.path + "/fig8.csv");
  const std::string out = hasel_plot(csv, dir.path + "/plot.log");
  EXPECT_NE(out.find("fig8.png"), std::string::npos) << out;
  // reference (black), stroke (blue), error (vermillion), command voltage (orange).
  expect_figure(dir.path + "/fig8", 1200, {"#000000", "#0072B2", "#D55E00", "#E69F00"});
  const std::string svg = plot::testing::slurp(dir.path + "/fig8.svg");
  EXPECT_NE(svg.find("stroke q [mm]"), std::string::npos);
  EXPECT_NE(svg.find("error e [µm]"), std::string::npos);
  EXPECT_NE(svg.find("max e_r on plateaus"), std::string::npos);
  EXPECT_NE(svg.find("Fig. 8 layout"), std::string::npos);
}

TEST(PlotFigures, SineLayoutsAndBodeSummaryOverAFolder) {
  TempDir dir("sine");
  run_scenario("fig10_sine_1hz.json", "ida_pbc_ia.json", 3.0, dir.path + "/s1.csv");
  run_scenario("fig10_sine_3hz.json", "ida_pbc_ia.json", 2.0, dir.path + "/s3.csv");
  const std::string out = hasel_plot(dir.path, dir.path + "/plot.log");
  EXPECT_NE(out.find("bode.png"), std::string::npos) << out;
  for (const char* f : {"/s1", "/s3"}) {
    expect_figure(dir.path + f, 1200, {"#000000", "#0072B2", "#D55E00"});
    const std::string svg = plot::testing::slurp(dir.path + f + ".svg");
    EXPECT_NE(svg.find("A_q/A_q* = "), std::string::npos) << f;
    EXPECT_NE(svg.find("lag "), std::string::npos) << f;
  }
  expect_figure(dir.path + "/bode", 1200, {plot::kPalette[4]}, 150);
  const std::string svg = plot::testing::slurp(dir.path + "/bode.svg");
  EXPECT_NE(svg.find("amplitude ratio [dB]"), std::string::npos);
  EXPECT_NE(svg.find("frequency f [Hz]"), std::string::npos);
}

TEST(PlotFigures, LoadStepLayoutShowsTheLoadAndItsRecovery) {
  TempDir dir("fig11");
  const std::string csv =
      run_scenario("fig11_disturbance.json", "ida_pbc_ia.json", 3.5, dir.path + "/fig11.csv");
  hasel_plot(csv + " --out-dir " + dir.path + "/figs", dir.path + "/plot.log");
  expect_figure(dir.path + "/figs/fig11", 1200, {"#000000", "#0072B2", "#D55E00", "#CC79A7"});
  const std::string svg = plot::testing::slurp(dir.path + "/figs/fig11.svg");
  EXPECT_NE(svg.find("load [g]"), std::string::npos);
  EXPECT_NE(svg.find("300 g at 2.00 s: peak"), std::string::npos);
}

TEST(PlotFigures, IdentificationMeasuredVsInitialAndIdentifiedModel) {
  TempDir dir("ident");
  const std::string csv =
      run_scenario("fig8_ramps.json", "ida_pbc_ia.json", 2.0, dir.path + "/id.csv");
  identify::PrepareOptions po;
  po.target_rate_Hz = 500;
  const auto e = identify::load_experiment(csv, po);
  const auto mf = model::load_model_file(kSrc + "/deploy/models/default_rig.json");
  auto off = mf.params;
  off.eps_r *= 0.8;  // a visibly different "initial" model
  const auto pngs = cli::write_identification_figures({e}, off, mf.params, dir.path + "/fit_");
  ASSERT_EQ(pngs.size(), 1u);
  const std::string base = pngs[0].substr(0, pngs[0].size() - 4);
  expect_figure(base, 1200, {"#000000", "#E69F00", "#0072B2", "#009E73"});
  // `hasel plot` on the folder draws it again from its CSV.
  fs::remove(base + ".png");
  hasel_plot(dir.path + " --out-dir " + dir.path + "/again", dir.path + "/plot.log");
  expect_figure(dir.path + "/again/" + fs::path(base).filename().string(), 1200,
                {"#000000", "#E69F00", "#0072B2"});
}
