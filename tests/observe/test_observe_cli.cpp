// `hasel topics`, `echo`, `hz` against a running real-time rig (domain 224; the rig topics and
// the recorder's Observation topic), and `hasel
// replay` of its recording into `hasel echo` (domain 225): what the tools print is checked
// against the recording (same seq, sample time and values), not against fixed numbers.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <regex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "hasel/recording/reader.hpp"
#include "hasel_cli.hpp"

namespace fs = std::filesystem;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

namespace {

const std::string kSrc = HASEL_SOURCE_DIR;

using hasel_test::slurp;
using Cli = hasel_test::BackgroundCli;

std::vector<json> json_lines(const std::string& text) {
  std::vector<json> out;
  std::istringstream in(text);
  for (std::string line; std::getline(in, line);) {
    if (!line.empty() && line[0] == '{') out.push_back(json::parse(line));
  }
  return out;
}

// The recorded Measurement rows of actuator 0 by seq: {sample_time_ns, q_m, i_A, v_monitor_V}.
std::map<uint64_t, std::vector<double>> recorded_measurements(const std::string& db) {
  hasel::recording::RecordingReader r(db);
  const auto cols = r.columns("hasel/eng/measurement", {"seq", "q_m", "i_A", "v_monitor_V"}, 0u);
  std::map<uint64_t, std::vector<double>> out;
  for (std::size_t k = 0; k < cols[0].size(); ++k)
    out[static_cast<uint64_t>(cols[0][k])] = {cols[1][k], cols[2][k], cols[3][k]};
  return out;
}

void expect_echo_matches(const std::vector<json>& lines, const std::string& db, std::size_t min) {
  const auto rec = recorded_measurements(db);
  ASSERT_GE(lines.size(), min);
  for (const json& j : lines) {
    EXPECT_EQ(j["actuator_id"], 0);
    const auto it = rec.find(j["seq"].get<uint64_t>());
    ASSERT_NE(it, rec.end()) << "echoed seq " << j["seq"] << " not in " << db;
    EXPECT_EQ(j["q_m"].get<double>(), it->second[0]) << j.dump();
    EXPECT_EQ(j["i_A"].get<double>(), it->second[1]) << j.dump();
    EXPECT_EQ(j["v_monitor_V"].get<double>(), it->second[2]) << j.dump();
  }
}

}  // namespace

// A real-time `hasel rig` (the amplifier ends with the plant in real time too) watched by
// topics / echo / hz, then its recording replayed into echo.
TEST(ObserveCli, TopicsEchoHzAgainstARealTimeRigThenReplay) {
  const fs::path dir =
      fs::temp_directory_path() / ("hasel_observe_cli-" + std::to_string(getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  const std::string tag = "observe-cli-" + std::to_string(getpid());
  const std::string d = dir.string();
  // The rig configuration with the health verdict reported, not enforced: this test checks the
  // observe tools against whatever the real-time run did on a shared machine (its watchdog
  // trips and deadline misses under load are the verdict's business: health_integration_tests).
  json cfg = json::parse(std::ifstream(kSrc + "/deploy/services/rig_realtime.json"));
  for (const char* k : {"scenario", "controller_file"})
    cfg[k] = (fs::path(kSrc) / "deploy/services" / cfg[k].get<std::string>())
                 .lexically_normal()
                 .string();
  cfg["health"]["enforce"] = false;
  const std::string cfg_path = d + "/rig_realtime.json";
  std::ofstream(cfg_path) << cfg.dump(2);
  Cli rig({"rig", "--config", cfg_path, "--duration", "8", "--domain", "224", "--tag", tag,
           "--run-dir", d, "--name", "rt", "--progress", "0.5", "--timeout", "120"},
          d + "/rig.log");
  // Wait until the plant runs (the rig's progress line shows recorded cycles).
  const auto t0 = Clock::now();
  while (rig.output().find("cycles/s recorded") == std::string::npos) {
    ASSERT_TRUE(rig.running()) << rig.output();
    ASSERT_LT(std::chrono::duration<double>(Clock::now() - t0).count(), 60) << rig.output();
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  const std::vector<std::string> on = {"--domain", "224", "--tag", tag};
  auto with = [&](std::vector<std::string> a) {
    a.insert(a.end(), on.begin(), on.end());
    return a;
  };
  Cli topics(with({"topics", "--json", "--wait", "1.5"}), d + "/topics.log");
  Cli echo(with({"echo", "measurement", "--actuator", "0", "-n", "20", "--duration", "20"}),
           d + "/echo.log");
  Cli hz(with({"hz", "eng/measurement", "--window", "1", "--duration", "3.2"}), d + "/hz.log");
  // The recorder's Observation topic, named like any other.
  Cli echo_obs(
      with({"echo", "observe/actuator", "--actuator", "0", "-n", "10", "--duration", "20"}),
      d + "/echo_obs.log");
  Cli hz_obs(with({"hz", "Observation", "--window", "1", "--duration", "3.2"}), d + "/hz_obs.log");
  ASSERT_EQ(topics.wait(30), 0) << topics.output();
  ASSERT_EQ(echo_obs.wait(30), 0) << echo_obs.output();
  ASSERT_EQ(hz_obs.wait(30), 0) << hz_obs.output();
  ASSERT_EQ(echo.wait(30), 0) << echo.output();
  ASSERT_EQ(hz.wait(30), 0) << hz.output();
  ASSERT_EQ(rig.wait(120), 0) << rig.output();
  const std::string db = d + "/rt.db";

  // topics: the rig's processes with their endpoints, the recorder's readers in partition sim.
  const json view = json::parse(topics.output());
  std::map<std::string, int> writers_of;
  bool recorder_reads_sim = false, self_seen = false;
  for (const auto& p : view["participants"]) {
    self_seen = self_seen || p["self"].get<bool>();
    for (const auto& e : p["endpoints"]) {
      if (e["kind"] == "writer") ++writers_of[e["topic"].get<std::string>()];
      if (p["process"].get<std::string>().find("recorder") != std::string::npos &&
          e["kind"] == "reader" && e["topic"] == "hasel/dev/adc_frame") {
        for (const auto& part : e["partitions"])
          recorder_reads_sim = recorder_reads_sim || part == "sim";
      }
    }
  }
  EXPECT_TRUE(self_seen);
  EXPECT_GE(view["participants"].size(), 7u) << view.dump(1);  // 6 processes + this tool
  for (const char* t : {"hasel/eng/measurement", "hasel/eng/reference", "hasel/eng/voltage_command",
                        "hasel/dev/adc_frame", "hasel/dev/dac_command", "hasel/sys/heartbeat"})
    EXPECT_GE(writers_of[t], 1) << t;
  EXPECT_TRUE(recorder_reads_sim);
  // topics: the Observation topic with its type, written by the recorder.
  bool obs_listed = false;
  for (const auto& p : view["participants"]) {
    for (const auto& e : p["endpoints"]) {
      if (e["kind"] == "writer" && e["topic"] == "hasel/observe/actuator") {
        EXPECT_EQ(e["type"], "hasel::Observation");
        EXPECT_NE(p["process"].get<std::string>().find("recorder"), std::string::npos) << p.dump();
        obs_listed = true;
      }
    }
  }
  EXPECT_TRUE(obs_listed) << view.dump(1);

  // echo: 20 samples of actuator 0, each equal to its recorded row.
  const auto lines = json_lines(echo.output());
  EXPECT_EQ(lines.size(), 20u);
  expect_echo_matches(lines, db, 20);

  // hz: each window's count is what the rig published in that window's sample-time range
  // (the recording's rows there; a best-effort reader may miss a few under load, never more).
  const std::regex re(
      R"(\(([0-9]+) samples in [0-9.]+ s\) +[0-9.]+ /s of sample time  \(sample_time_ns ([0-9]+) \.\. ([0-9]+)\))");
  hasel::recording::RecordingReader rr(db);
  const auto times = rr.columns("hasel/eng/measurement", {"sample_time_ns"}, 0u)[0];
  int windows = 0;
  const std::string hz_out = hz.output();
  for (std::sregex_iterator it(hz_out.begin(), hz_out.end(), re), end; it != end; ++it) {
    const long n = std::stol((*it)[1]);
    const double a = std::stod((*it)[2]), b = std::stod((*it)[3]);
    const long recorded =
        std::count_if(times.begin(), times.end(), [&](double t) { return t >= a && t <= b; });
    EXPECT_LE(n, recorded) << hz_out;
    EXPECT_GE(n, 0.9 * static_cast<double>(recorded)) << hz_out;
    ++windows;
  }
  EXPECT_GE(windows, 2) << hz_out;

  // echo of the Observation topic: 10 Observations of actuator 0 in order; their points are
  // recorded Measurements of their sample time, the latest Measurement a recorded row.
  const auto obs = json_lines(echo_obs.output());
  ASSERT_EQ(obs.size(), 10u) << echo_obs.output();
  const auto rec = recorded_measurements(db);
  // sample_time_ns -> q_m of the recorded Measurements; the reader gives doubles, so the key is
  // the sample time as a double (CLOCK_REALTIME ns to 256 ns; the samples are 1 ms apart).
  std::map<double, double> q_at;
  {
    hasel::recording::RecordingReader r(db);
    const auto c = r.columns("hasel/eng/measurement", {"sample_time_ns", "q_m"}, 0u);
    for (std::size_t k = 0; k < c[0].size(); ++k) q_at[c[0][k]] = c[1][k];
  }
  std::size_t points = 0;
  for (std::size_t i = 0; i < obs.size(); ++i) {
    const json& o = obs[i];
    EXPECT_EQ(o["actuator_id"], 0);
    if (i > 0) {
      EXPECT_EQ(o["seq"].get<uint64_t>(), obs[i - 1]["seq"].get<uint64_t>() + 1);
    }
    EXPECT_EQ(o["points"].size(), o["n_points"].get<std::size_t>());
    for (const json& p : o["points"]) {
      const auto it = q_at.find(static_cast<double>(p["sample_time_ns"].get<int64_t>()));
      ASSERT_NE(it, q_at.end()) << "point not recorded: " << p.dump();
      EXPECT_EQ(p["q_m"].get<double>(), it->second) << p.dump();
      ++points;
    }
    if (o.contains("measurement")) {
      const auto m = rec.find(o["measurement"]["seq"].get<uint64_t>());
      ASSERT_NE(m, rec.end()) << o["measurement"].dump();
      EXPECT_EQ(o["measurement"]["q_m"].get<double>(), m->second[0]);
    }
  }
  EXPECT_GT(points, 0u);
  // hz of the Observation topic: about 40 per second and actuator (the rig has one).
  const std::regex obs_re(R"(hz: +([0-9.]+) /s wall  \(([0-9]+) samples)");
  int obs_windows = 0;
  const std::string hz_obs_out = hz_obs.output();
  EXPECT_NE(hz_obs_out.find("hz: hasel/observe/actuator on domain 224"), std::string::npos)
      << hz_obs_out;
  for (std::sregex_iterator it(hz_obs_out.begin(), hz_obs_out.end(), obs_re), end; it != end;
       ++it) {
    const double rate = std::stod((*it)[1]);
    EXPECT_GT(rate, 20.0) << hz_obs_out;
    EXPECT_LT(rate, 45.0) << hz_obs_out;
    ++obs_windows;
  }
  EXPECT_GE(obs_windows, 2) << hz_obs_out;

  // replay into another domain, listened to by echo: the recorded samples come back.
  Cli echo2({"echo", "measurement", "--actuator", "0", "-n", "50", "--duration", "60", "--domain",
             "225", "--tag", tag},
            d + "/echo2.log");
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  Cli replay(
      {"replay", db, "--domain", "225", "--tag", tag, "--mode", "original", "--settle", "1.5"},
      d + "/replay.log");
  ASSERT_EQ(replay.wait(60), 0) << replay.output();
  ASSERT_EQ(echo2.wait(30), 0) << echo2.output() << replay.output();
  expect_echo_matches(json_lines(echo2.output()), db, 50);
  EXPECT_NE(replay.output().find("hasel/eng/measurement"), std::string::npos) << replay.output();
  EXPECT_EQ(replay.output().find("voltage_command"), std::string::npos) << "commands replayed";

  if (!::testing::Test::HasFailure()) fs::remove_all(dir);
}

TEST(ObserveCli, BadTopicAndRefusedCommandReplayNameTheProblem) {
  const std::string d = fs::temp_directory_path().string();
  Cli bad({"echo", "nosuchtopic", "--domain", "226", "--duration", "1"}, d + "/observe_bad.log");
  EXPECT_EQ(bad.wait(30), 1);
  EXPECT_NE(bad.output().find("unknown topic 'nosuchtopic'"), std::string::npos) << bad.output();
  Cli norep({"replay", kSrc + "/README.md", "--topic", "observe/actuator", "--domain", "226"},
            d + "/observe_bad3.log");
  EXPECT_EQ(norep.wait(30), 1);
  EXPECT_NE(norep.output().find("the Observation topic is not recorded"), std::string::npos)
      << norep.output();
  Cli nohz({"hz", "clock_tick", "--actuator", "0", "--domain", "226", "--duration", "1"},
           d + "/observe_bad2.log");
  EXPECT_EQ(nohz.wait(30), 1);
  EXPECT_NE(nohz.output().find("not per actuator"), std::string::npos) << nohz.output();
}
