#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>

#include "hasel/control/tune.hpp"
#include "hasel/model/model_file.hpp"
#include "test_support.hpp"

using namespace hasel;
using namespace hasel::control;

TEST(Tune, StabilityMarginSeparatesStableFromUnstableGains) {
  const auto p = model::default_rig_params();
  auto c = load_controller_file(test::deploy("controllers/ida_pbc_ia.json")).controller;
  EXPECT_GT(stability_margin(c, p, 0.5e-3, 5e-3, 1.5), 0.0);
  // kQ C > 2 at the top of the range: the per-period charge correction overshoots and diverges.
  c.gains.kQ_per_F = 3.0 / model::HaselModel(p, 0.2).capacitance(5e-3);
  EXPECT_LT(stability_margin(c, p, 0.5e-3, 5e-3), 0.0);
}

TEST(Tune, SearchDoesNotMakeTheCostWorseAndWritesALoadableFile) {
  auto sc = load_scenario_file(test::deploy("scenarios/fig11_disturbance.json")).config;
  sc.duration_s = 3.5;  // the load step at 2 s: a short but telling case
  std::vector<TuneCase> cases{{"fig11_short", sc, 1.0}};
  auto start = load_controller_file(test::deploy("controllers/ida_pbc_ia.json"));
  start.controller.gains.Ki_ohm_per_F /= 4;  // a deliberately sluggish start
  TuneOptions opt;
  opt.max_evaluations = 6;
  TuneScore before, after;
  const auto tuned = tune(start, cases, opt, &before, &after);
  std::printf("tune: cost %.4f -> %.4f, Ki %.3g -> %.3g\n", before.cost, after.cost,
              start.controller.gains.Ki_ohm_per_F, tuned.controller.gains.Ki_ohm_per_F);
  EXPECT_LT(after.cost, before.cost);
  EXPECT_GE(after.stability_margin, 0.0);
  const auto path = (std::filesystem::temp_directory_path() / "hasel_tuned_test.json").string();
  save_controller_file(tuned, path);
  const auto back = load_controller_file(path);
  std::remove(path.c_str());
  EXPECT_DOUBLE_EQ(back.controller.gains.Ki_ohm_per_F, tuned.controller.gains.Ki_ohm_per_F);
}
