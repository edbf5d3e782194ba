// `hasel experiment`'s record diagnosed as it is written: its i_A is the mean current over each
// sample interval (the charge delivered / T, what the models' sampled current is) and its V is
// held between samples (the amplifier reaches each period's command within microseconds and
// holds it; sidecar "v_between_samples": "hold"), so an effect-free closed-loop run of Fig. 8
// is no_discrepancy. (With the instantaneous current as i_A the current fits at about -9400 %;
// with V read as linear between samples the baseline chi2/n is 79 instead of 5.6:
// docs/discrepancy.md.)
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <string>

#include "hasel/control/closed_loop.hpp"
#include "hasel/control/config_files.hpp"
#include "hasel/discrepancy/diagnose.hpp"
#include "hasel/io/experiment_csv.hpp"

namespace hd = hasel::discrepancy;
namespace hi = hasel::identify;
namespace hc = hasel::control;

namespace {

hasel::io::Experiment fig8_record(double duration_s) {
  const std::string deploy = std::string(HASEL_SOURCE_DIR) + "/deploy/";
  const auto sf = hc::load_scenario_file(deploy + "scenarios/fig8_ramps.json");
  auto cfg = hc::with_controller(sf.config,
                                 hc::load_controller_file(deploy + "controllers/ida_pbc_ia.json"));
  cfg.duration_s = duration_s;
  const auto r = hc::run_closed_loop(cfg);
  EXPECT_FALSE(r.failed) << r.error;
  // Through the file, as the CLI reads it.
  // One folder per test process: ctest runs this file's tests in parallel.
  const auto dir = std::filesystem::temp_directory_path() /
                   ("hasel_test_experiment_record_" + std::to_string(::getpid()));
  std::filesystem::create_directories(dir);
  const std::string path = (dir / "fig8.csv").string();
  hasel::io::write_experiment(hc::to_experiment(r, cfg), path);
  auto e = hasel::io::read_experiment(path);
  std::filesystem::remove_all(dir);
  return e;
}

}  // namespace

TEST(ExperimentRecord, CurrentIsTheMeanOverEachSampleInterval) {
  const auto e = fig8_record(1.0);
  const auto& t = e.column("t_s");
  const auto& i = e.column("i_A");
  const auto& Q = e.column("Q_C");  // no leakage or retention: the delivered charge is Q
  ASSERT_TRUE(e.has("i_inst_A"));
  EXPECT_EQ(i[0], 0.0);
  double worst = 0, peak = 0;
  for (std::size_t k = 1; k < t.size(); ++k) {
    const double mean = (Q[k] - Q[k - 1]) / (t[k] - t[k - 1]);
    worst = std::max(worst, std::abs(i[k] - mean));
    peak = std::max(peak, std::abs(mean));
  }
  std::printf("max |i_A - dQ/T| %.3g A of peak %.3g A\n", worst, peak);
  EXPECT_LT(worst, 1e-6 * peak);
  EXPECT_EQ(e.meta.value("v_between_samples", ""), "hold");
}

TEST(ExperimentRecord, AnEffectFreeClosedLoopRunIsNoDiscrepancy) {
  const auto raw = fig8_record(6.0);
  hi::PrepareOptions po;
  po.target_rate_Hz = 0;
  std::vector<hi::PreparedExperiment> fit{hi::prepare_experiment(raw, po)};
  hd::DiagnoseOptions o;
  o.num_threads = 1;
  o.input_hold.insert(fit[0].source);
  o.progress = [](const std::string& s) { std::printf("%s\n", s.c_str()); };
  hasel::model::ModelFile mf = hasel::model::load_model_file(std::string(HASEL_SOURCE_DIR) +
                                                             "/deploy/models/default_rig.json");
  const auto d = hd::diagnose(mf, fit, {}, o);
  ASSERT_EQ(d.experiments.size(), 1u);
  const auto& R = d.experiments[0];
  std::printf("fit q %.3f %% (ceiling %.3f), i %.3f %% (ceiling %.3f), verdict %s\n",
              R.nominal.fit_q, R.nominal.ceiling_q, R.nominal.fit_i, R.nominal.ceiling_i,
              d.verdict.c_str());
  EXPECT_GT(R.nominal.fit_i, 99.0);
  EXPECT_GT(R.nominal.fit_q, 99.9);
  EXPECT_EQ(d.verdict, "no_discrepancy") << d.suggestion;
  EXPECT_TRUE(d.effects.empty());
}
