// The main job (`hasel rig`, what ./run.sh runs) end to end: recorder + five services in
// lockstep over loopback DDS on a shortened Fig. 8 scenario, exported to CSV; the metrics
// computed from the CSV match the in-process run_closed_loop; every run in its own folder with
// its figure, a recording that stores its files. Domain ids (190-199):
//   190 shortened Fig. 8 vs run_closed_loop     191 a failing service -> non-zero exit
//   192 the emulated IIO rig (partition rig)    (none) hardware config refused without devices
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "hasel/control/config_files.hpp"
#include "hasel/io/experiment_csv.hpp"
#include "hasel/plot/png_image.hpp"
#include "hasel/recording/reader.hpp"
#include "hasel_cli.hpp"

namespace fs = std::filesystem;
using nlohmann::json;
using namespace hasel;

namespace {

const std::string kSrc = HASEL_SOURCE_DIR;

using hasel_test::CliRun;
using hasel_test::run_hasel;
using hasel_test::slurp;

// A fresh folder per test (kept when the test failed), its path as a string.
struct TempDir {
  explicit TempDir(const std::string& name) : dir("hasel_main_" + name), path(dir.path.string()) {}
  hasel_test::TempDir dir;
  std::string path;
};

}  // namespace

TEST(MainJob, RigFig8ExportMatchesInProcessRunner) {
  const double D = 2.0;  // approach, 0.5 mm plateau, half of the ramp to 3 mm
  TempDir dir("fig8");
  const std::string tag = "mainjob-" + std::to_string(getpid());
  const CliRun r = run_hasel({"rig", "--duration", "2", "--domain", "190", "--tag", tag,
                              "--out-dir", dir.path, "--name", "t", "--progress", "1"},
                             dir.path + "/hasel.log", 240);
  std::cout << r.output;
  ASSERT_EQ(r.status, 0) << r.output;
  EXPECT_NE(r.output.find("max e_r on plateaus"), std::string::npos);
  // The run's own folder <out>/t-YYYYMMDD-HHMMSS, and latest -> it.
  ASSERT_TRUE(fs::is_symlink(dir.path + "/latest"));
  const std::string run = fs::canonical(dir.path + "/latest").string();
  EXPECT_EQ(fs::path(run).filename().string().rfind("t-", 0), 0u) << run;
  EXPECT_EQ(fs::path(run).filename().string().size(), std::string("t-YYYYMMDD-HHMMSS").size())
      << run;
  ASSERT_TRUE(fs::exists(run + "/t.db"));
  EXPECT_FALSE(fs::exists(run + "/t.db-wal"));
  EXPECT_FALSE(fs::exists(run + "/t.db-shm"));
  EXPECT_TRUE(fs::exists(run + "/logs/plant_simulator.log"));
  {
    const recording::RecordingReader rec(run + "/t.db");
    EXPECT_FALSE(rec.meta().at("hasel_version").empty());
    std::vector<std::string> roles;
    for (const auto& f : rec.files()) {
      roles.push_back(f.role);
      if (f.role == "scenario") {
        EXPECT_EQ(f.content, slurp(kSrc + "/deploy/scenarios/fig8_ramps.json"));
      }
    }
    for (const char* role : {"run_config", "scenario", "controller"})
      EXPECT_NE(std::find(roles.begin(), roles.end(), role), roles.end()) << role;
    // Each service published its effective configuration (RunConfig, transient-local).
    std::vector<std::string> published;
    for (const auto& c : rec.run_configs()) {
      if (c.origin != "dds") continue;
      published.push_back(c.service);
      EXPECT_TRUE(nlohmann::json::parse(c.config_json).is_object()) << c.service;
    }
    for (const char* service : {"plant_simulator-0", "controller-0", "amplifier_output-0",
                                "sensor_acquisition-0", "reference_generator-0"})
      EXPECT_NE(std::find(published.begin(), published.end(), service), published.end()) << service;
  }
  // The figure (Fig. 8 layout) beside the CSV: reference black, stroke blue.
  ASSERT_TRUE(fs::exists(run + "/t.svg"));
  const plot::RgbImage png = plot::read_png(run + "/t.png");
  EXPECT_EQ(png.width, 1200u);
  EXPECT_GT(png.count_near("#0072B2", 40), 300u);
  EXPECT_GT(png.count_near("#D55E00", 40), 300u);
  const io::Experiment e = io::read_experiment(run + "/t.csv");
  ASSERT_TRUE(e.meta.contains("scenario")) << e.meta.dump();
  EXPECT_EQ(e.meta.value("t0_sample_time_ns", int64_t{-1}), 0);
  ASSERT_TRUE(e.has("q_true_m") && e.has("q_ref_m") && e.has("v_cmd_V"));

  auto sf = control::load_scenario_file(kSrc + "/deploy/scenarios/fig8_ramps.json");
  auto cf = control::load_controller_file(kSrc + "/deploy/controllers/ida_pbc_ia.json");
  auto cfg = control::with_controller(sf.config, cf);
  cfg.duration_s = D;
  const auto ip = control::run_closed_loop(cfg);
  ASSERT_FALSE(ip.failed) << ip.error;
  ASSERT_EQ(e.rows(), ip.rows.size());

  const auto& t = e.column("t_s");
  const auto& q = e.column("q_true_m");
  const auto& qr = e.column("q_ref_m");
  const auto& v = e.column("v_cmd_V");
  double max_dq = 0;
  for (std::size_t i = 0; i < e.rows(); ++i) {
    ASSERT_NEAR(t[i], ip.rows[i].t_s, 1e-9) << i;
    ASSERT_NEAR(qr[i], ip.rows[i].q_ref_m, 1e-12) << i;
    max_dq = std::max(max_dq, std::fabs(q[i] - ip.rows[i].q_m));
  }
  const auto m = control::compute_metrics({t, q, qr, v, v}, cfg.reference, {}, cfg.metrics);
  std::cout << "  CSV: rms " << m.rms_error_m * 1e6 << " um, max " << m.max_abs_error_m * 1e6
            << " um, max e_r plateau " << m.max_er_plateau << "; in-process: rms "
            << ip.metrics.rms_error_m * 1e6 << " um, max " << ip.metrics.max_abs_error_m * 1e6
            << " um, e_r " << ip.metrics.max_er_plateau << "; max |q_rig - q_ip| " << max_dq * 1e6
            << " um\n";
  EXPECT_LT(max_dq, 10e-6);  // ADC quantisation is the only modelled difference
  EXPECT_NEAR(m.rms_error_m, ip.metrics.rms_error_m, 0.1 * ip.metrics.rms_error_m + 1e-6);
  EXPECT_NEAR(m.max_abs_error_m, ip.metrics.max_abs_error_m,
              0.1 * ip.metrics.max_abs_error_m + 2e-6);
  EXPECT_NEAR(m.max_er_plateau, ip.metrics.max_er_plateau, 0.01);
  ASSERT_EQ(m.plateaus.size(), ip.metrics.plateaus.size());
  ASSERT_FALSE(m.plateaus.empty());
  EXPECT_LT(m.plateaus[0].max_er, 0.05);

  // `hasel metrics` on the CSV prints the same table (scenario from the sidecar).
  const CliRun mr = run_hasel({"metrics", run + "/t.csv"}, dir.path + "/metrics.log", 60);
  ASSERT_EQ(mr.status, 0) << mr.output;
  EXPECT_NE(mr.output.find("q from q_true_m"), std::string::npos) << mr.output;
  EXPECT_NE(mr.output.find("fig8_ramps.json"), std::string::npos) << mr.output;
}

TEST(MainJob, FailingServiceGivesNonZeroExitNamingIt) {
  TempDir dir("fail");
  json cfg = json::parse(slurp(kSrc + "/deploy/services/rig_lockstep.json"));
  cfg["scenario"] = kSrc + "/deploy/scenarios/fig8_ramps.json";
  cfg["controller_file"] = kSrc + "/deploy/controllers/ida_pbc_ia.json";
  cfg["amplifier_output"]["watchdog_periods"] = 0;  // configuration error: exit status 2
  const std::string path = dir.path + "/bad.json";
  std::ofstream(path) << cfg.dump(2);
  const CliRun r =
      run_hasel({"rig", "--config", path, "--duration", "0.2", "--domain", "191", "--tag",
                 "mainfail-" + std::to_string(getpid()), "--out-dir", dir.path, "--progress", "0"},
                dir.path + "/hasel.log", 120);
  std::cout << r.output;
  EXPECT_NE(r.status, 0);
  EXPECT_NE(r.status, -1) << "timed out";
  EXPECT_NE(r.output.find("amplifier_output exited with status 2"), std::string::npos) << r.output;
}

TEST(MainJob, ExistingRunDirIsNotOverwritten) {
  TempDir dir("keep");
  fs::create_directories(dir.path + "/run");
  std::ofstream(dir.path + "/run/t.db") << "an earlier recording";
  const CliRun r = run_hasel({"rig", "--duration", "0.1", "--domain", "191", "--tag",
                              "mainkeep-" + std::to_string(getpid()), "--run-dir",
                              dir.path + "/run", "--name", "t", "--progress", "0"},
                             dir.path + "/hasel.log", 60);
  EXPECT_NE(r.status, 0);
  EXPECT_NE(r.output.find("t.db: exists"), std::string::npos) << r.output;
  EXPECT_EQ(slurp(dir.path + "/run/t.db"), "an earlier recording");
}

TEST(MainJob, HardwareConfigWithoutDevicesIsRefusedNamingWhy) {
  TempDir dir("hw");
  const CliRun r =
      run_hasel({"rig", "--config", kSrc + "/deploy/services/rig_iio.json", "--duration", "1",
                 "--domain", "193", "--out-dir", dir.path, "--progress", "0"},
                dir.path + "/hasel.log", 30);
  EXPECT_NE(r.status, 0);
  EXPECT_NE(r.output.find("runs on hardware (no plant_simulator section)"), std::string::npos)
      << r.output;
  EXPECT_NE(r.output.find("does not exist"), std::string::npos) << r.output;
  EXPECT_FALSE(fs::exists(dir.path + "/latest")) << "refused before any run folder";
}

TEST(MainJob, EmulatedIioRigRecordsItsPartitionAndRemovesTheTree) {
  TempDir dir("iio");
  const std::string tag = "mainiio-" + std::to_string(getpid());
  const CliRun r = run_hasel({"rig", "--config", kSrc + "/deploy/services/rig_emulated.json",
                              "--duration", "0.5", "--domain", "192", "--tag", tag, "--out-dir",
                              dir.path, "--name", "emu", "--progress", "0", "--no-plot"},
                             dir.path + "/hasel.log", 240);
  std::cout << r.output;
  ASSERT_EQ(r.status, 0) << r.output;
  EXPECT_NE(r.output.find("partition rig"), std::string::npos) << r.output;
  const std::string run = fs::canonical(dir.path + "/latest").string();
  const recording::RecordingReader rec(run + "/emu.db");
  for (const char* topic : {"hasel/dev/adc_frame", "hasel/dev/dac_command", "hasel/sim/truth"}) {
    EXPECT_GT(rec.count(topic, std::nullopt, std::string("rig")), 400) << topic;
  }
  EXPECT_FALSE(fs::exists("/dev/shm/hasel-iio-" + tag)) << "temporary IIO tree left";
  EXPECT_FALSE(fs::exists(run + "/emu.png")) << "--no-plot";
  const io::Experiment e = io::read_experiment(run + "/emu.csv");
  EXPECT_TRUE(e.has("v_monitor_V"));
  EXPECT_EQ(e.meta.value("partition", std::string()), "rig");
}
