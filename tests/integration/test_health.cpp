// The run health verdict end to end: `hasel rig` and `hasel launch` on short lockstep runs of
// Fig. 8 end with "health: PASS" and status 0 against the default thresholds, and with
// "health: FAIL" naming the figure and status 4 when the configuration's `health` section
// sets a threshold the run exceeds; a bad `health` key is refused before anything starts; a
// real-time deployment's recording begins at sample 0 of every stream of the loop.
// Loopback DDS, domain ids 187-189 and 75, a discovery tag per test.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "hasel/recording/reader.hpp"
#include "hasel_cli.hpp"

namespace {

namespace fs = std::filesystem;
using nlohmann::json;

const std::string kSrc = HASEL_SOURCE_DIR;

using hasel_test::CliRun;

// Runs hasel with `args` to its end (stopped after 10 min), stdout and stderr into `log`.
CliRun hasel(const std::vector<std::string>& args, const std::string& log) {
  return hasel_test::run_hasel(args, log, 600);
}

class HealthRun : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() /
           ("hasel_health-" + std::to_string(getpid()) + "-" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override {
    if (!HasFailure()) fs::remove_all(dir_);
  }
  // deploy/services/rig_lockstep.json with absolute paths, 0.5 s of Fig. 8, and `health`.
  std::string rig_config(const json& health) const {
    json cfg = json::parse(std::ifstream(kSrc + "/deploy/services/rig_lockstep.json"));
    for (const char* k : {"scenario", "controller_file"})
      cfg[k] = (fs::path(kSrc) / "deploy/services" / cfg[k].get<std::string>())
                   .lexically_normal()
                   .string();
    cfg["plant_simulator"]["duration_s"] = 0.5;
    if (!health.is_null()) cfg["health"] = health;
    const std::string p = (dir_ / "rig.json").string();
    std::ofstream(p) << cfg.dump(2);
    return p;
  }
  CliRun rig(const std::string& config, int domain, const std::string& name) const {
    return hasel(
        {"rig", "--config", config, "--domain", std::to_string(domain), "--tag",
         "health-" + name + "-" + std::to_string(getpid()), "--run-dir", (dir_ / name).string(),
         "--name", "h", "--no-plot", "--progress", "0", "--timeout", "120"},
        (dir_ / (name + ".log")).string());
  }
  fs::path dir_;
};

TEST_F(HealthRun, RigPassesWithinTheDefaultThresholds) {
  const CliRun r = rig(rig_config(nullptr), 187, "pass");
  EXPECT_EQ(r.status, 0) << r.output;
  EXPECT_NE(r.output.find("rig: health: PASS"), std::string::npos) << r.output;
  // Each service's own summary carries its verdict too.
  const std::string amp =
      hasel_test::slurp((dir_ / "pass" / "logs" / "amplifier_output.log").string());
  EXPECT_NE(amp.find("amplifier_output-0: health: PASS"), std::string::npos) << amp;
  EXPECT_NE(amp.find("\"health\":{"), std::string::npos) << amp;
}

TEST_F(HealthRun, RigFailsWithStatus4NamingTheExceededFigure) {
  // Fig. 8's first 0.5 s tracks to tens of um RMS: a 1 nm threshold is exceeded.
  const CliRun r = rig(rig_config(json{{"max_tracking_rms_m", 1e-9}}), 188, "fail");
  EXPECT_EQ(r.status, 4) << r.output;
  EXPECT_NE(r.output.find("rig: health: FAIL"), std::string::npos) << r.output;
  EXPECT_NE(r.output.find("tracking RMS error"), std::string::npos) << r.output;
  // The run itself completed: its recording and export are there.
  EXPECT_TRUE(fs::exists(dir_ / "fail" / "h.db"));
  EXPECT_TRUE(fs::exists(dir_ / "fail" / "h.csv"));

  // enforce false: the same verdict, printed, exit status 0.
  const CliRun r2 =
      rig(rig_config(json{{"max_tracking_rms_m", 1e-9}, {"enforce", false}}), 188, "report");
  EXPECT_EQ(r2.status, 0) << r2.output;
  EXPECT_NE(r2.output.find("rig: health: FAIL"), std::string::npos) << r2.output;
}

TEST_F(HealthRun, BadHealthKeyIsRefusedBeforeTheRun) {
  const CliRun r = rig(rig_config(json{{"max_watchdog_trip", 0}}), 188, "badkey");
  EXPECT_EQ(r.status, 1) << r.output;
  EXPECT_NE(r.output.find("key 'health.max_watchdog_trip': unknown key"), std::string::npos)
      << r.output;
  EXPECT_FALSE(fs::exists(dir_ / "badkey" / "h.db"));
}

TEST_F(HealthRun, LaunchJudgesTheDeploymentsThresholds) {
  // deploy/deployments/sim.json on a 0.5 s services file, once as it is, once with a
  // threshold the run exceeds.
  const std::string cfg = rig_config(nullptr);
  for (const bool fail : {false, true}) {
    json d = json::parse(std::ifstream(kSrc + "/deploy/deployments/sim.json"));
    for (auto& s : d["services"]) {
      if (s.contains("config")) s["config"] = cfg;
      if (s.contains("args")) {
        for (auto& a : s["args"]) {
          if (a == "deploy/services/rig_lockstep.json") a = cfg;
        }
      }
    }
    if (fail) d["health"] = {{"max_tracking_rms_m", 1e-9}};
    const std::string name = fail ? "launch_fail" : "launch_pass";
    const std::string file = (dir_ / (name + ".json")).string();
    std::ofstream(file) << d.dump(2);
    const CliRun r =
        hasel({"launch", file, "--domain", "189", "--tag", name + "-" + std::to_string(getpid()),
               "--run-dir", (dir_ / name).string(), "--root", kSrc},
              (dir_ / (name + ".log")).string());
    if (fail) {
      EXPECT_EQ(r.status, 4) << r.output;
      EXPECT_NE(r.output.find("[launch] run: health: FAIL"), std::string::npos) << r.output;
      EXPECT_NE(r.output.find("tracking RMS error"), std::string::npos) << r.output;
    } else {
      EXPECT_EQ(r.status, 0) << r.output;
      EXPECT_NE(r.output.find("[launch] run: health: PASS"), std::string::npos) << r.output;
    }
  }
}

// deploy/deployments/sim-realtime.json on 1 s of its services file (real time, 1 kHz): the plant
// waits for the recorder (--wait-for recorder) and lets discovery settle, so the recording
// holds sample 0 of every stream the loop writes from its first tick on (the loss table's
// first seq 0) and no gap at the head. The verdict is not enforced: the deadline figures of a
// loaded machine are not what this test is about.
TEST_F(HealthRun, RealtimeRecordingBeginsAtTheFirstSample) {
  json cfg = json::parse(std::ifstream(kSrc + "/deploy/services/rig_realtime.json"));
  for (const char* k : {"scenario", "controller_file"})
    cfg[k] = (fs::path(kSrc) / "deploy/services" / cfg[k].get<std::string>())
                 .lexically_normal()
                 .string();
  cfg["plant_simulator"]["duration_s"] = 1.0;
  const std::string services = (dir_ / "rig_realtime.json").string();
  std::ofstream(services) << cfg.dump(2);
  json d = json::parse(std::ifstream(kSrc + "/deploy/deployments/sim-realtime.json"));
  for (auto& s : d["services"]) {
    if (s.contains("config")) s["config"] = services;
    if (s.contains("args")) {
      for (auto& a : s["args"]) {
        if (a == "deploy/services/rig_realtime.json") a = services;
      }
    }
  }
  d["health"] = {{"enforce", false}};
  const std::string file = (dir_ / "rt.json").string();
  std::ofstream(file) << d.dump(2);
  const CliRun r =
      hasel({"launch", file, "--domain", "75", "--tag", "rt-head-" + std::to_string(getpid()),
             "--run-dir", (dir_ / "rt").string(), "--root", kSrc},
            (dir_ / "rt.log").string());
  ASSERT_EQ(r.status, 0) << r.output;
  const hasel::recording::RecordingReader rd((dir_ / "rt" / "sim-realtime.db").string());
  std::map<std::string, uint64_t> first;
  for (const auto& st : rd.losses()) first[st.topic] = st.first_seq;
  for (const char* t : {"hasel/dev/adc_frame", "hasel/sim/truth", "hasel/eng/measurement",
                        "hasel/eng/voltage_command", "hasel/eng/reference"}) {
    ASSERT_TRUE(first.count(t)) << t << " has no stream in the recording\n" << r.output;
    EXPECT_EQ(first[t], 0u) << t << ": the recording misses its first " << first[t] << " samples\n"
                            << r.output;
  }
}

}  // namespace
