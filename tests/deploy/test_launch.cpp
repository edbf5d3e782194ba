// `hasel launch` end to end on loopback DDS (domain ids 160-168, a tag per test and process):
//   160 the sim deployment on a 0.5 s scenario: exit 0, every line prefixed, recording written
//   161 SIGKILL of one child: the launcher fails at once naming it and stops the others
//   162 --only: exactly one service starts; --duration ends it with exit 0
//   163 SIGINT to the launcher: forwarded, everything stops, exit 130
//   164 the sim-fleet deployment (four actuators) on a 0.5 s scenario: every actuator recorded
//   165 the sim-composed deployment (the loop's five services in one `hasel container`)
#include <gtest/gtest.h>
#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <map>
#include <nlohmann/json.hpp>
#include <regex>
#include <thread>

#include "hasel/deploy/process.hpp"
#include "hasel_cli.hpp"

namespace fs = std::filesystem;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

namespace {

const std::string kSrc = HASEL_SOURCE_DIR;

struct TempDir : hasel_test::TempDir {
  TempDir() : hasel_test::TempDir("deploy_launch") {}
};

std::string tag(const char* what) { return std::string(what) + "-" + std::to_string(getpid()); }

/// A copy of a deployment (default sim) on a config whose scenario lasts `duration_s` (0 = as
/// is), with absolute paths so it runs from `dir`. Returns the deployment file.
std::string short_sim(const fs::path& dir, double duration_s,
                      const std::string& deployment = "sim") {
  json cfg = json::parse(hasel_test::slurp(kSrc + "/deploy/services/rig_lockstep.json"));
  for (const char* k : {"scenario", "controller_file", "model"}) {
    if (cfg.contains(k))
      cfg[k] = (fs::path(kSrc) / "deploy/services" / cfg[k].get<std::string>())
                   .lexically_normal()
                   .string();
  }
  if (duration_s > 0) cfg["plant_simulator"]["duration_s"] = duration_s;
  cfg["plant_simulator"]["wait_for"] = {"recorder"};
  std::ofstream(dir / "rig.json") << cfg.dump(2);
  json d = json::parse(hasel_test::slurp(kSrc + "/deploy/deployments/" + deployment + ".json"));
  for (auto& s : d["services"]) {
    if (s.contains("config")) s["config"] = (dir / "rig.json").string();
    if (!s.contains("args")) continue;
    json& args = s["args"];
    for (std::size_t i = 0; i + 1 < args.size(); ++i) {
      if (args[i] == "--run-config") args[i + 1] = (dir / "rig.json").string();
    }
  }
  const fs::path f = dir / (deployment + ".json");  // the name of the deployment is the file's stem
  std::ofstream(f) << d.dump(2);
  return f.string();
}

/// A running `hasel launch`, its output in a file.
struct Launch {
  std::unique_ptr<hasel::deploy::ChildProcess> child;
  std::string log;
  Launch(const std::vector<std::string>& args, const fs::path& dir)
      : log((dir / "launch.log").string()) {
    hasel::deploy::ProcessSpec spec;
    spec.name = "hasel";
    spec.exe = HASEL_CLI_EXE;
    spec.args = {"launch"};
    spec.args.insert(spec.args.end(), args.begin(), args.end());
    spec.args.insert(spec.args.end(), {"--bin-dir", HASEL_SERVICES_DIR});
    spec.log_file = log;
    child = std::make_unique<hasel::deploy::ChildProcess>(spec);
  }
  std::string output() const { return hasel_test::slurp(log); }
  /// "started <name> (pid N)" lines so far.
  std::map<std::string, pid_t> pids() const {
    std::map<std::string, pid_t> out;
    static const std::regex re(R"(\[launch\] +started (\S+) \(pid (\d+)\))");
    for (const auto& l : hasel_test::lines_of(output())) {
      std::smatch m;
      if (std::regex_search(l, m, re)) out[m[1]] = static_cast<pid_t>(std::stol(m[2]));
    }
    return out;
  }
  /// Waits until `pred(output)` or timeout; false on timeout or if the launcher exited.
  template <typename P>
  bool wait_for(P pred, double timeout_s) {
    const auto end = Clock::now() + std::chrono::duration<double>(timeout_s);
    while (Clock::now() < end) {
      if (pred(output())) return true;
      if (child->poll()) return pred(output());
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    return false;
  }
};

bool alive(pid_t pid) {
  // A reaped child is gone; the launcher reaps its children before it exits.
  return ::kill(pid, 0) == 0 && fs::exists("/proc/" + std::to_string(pid));
}

}  // namespace

TEST(Launch, SimEndToEndExitsZeroWithPrefixedLogs) {
  TempDir t;
  const std::string f = short_sim(t.path, 0.5);
  Launch l(
      {f, "--domain", "160", "--tag", tag("launch160"), "--run-dir", (t.path / "run").string()},
      t.path);
  const auto st = l.child->wait(180);
  ASSERT_TRUE(st.has_value()) << "launcher did not end\n" << l.output();
  const std::string out = l.output();
  EXPECT_EQ(*st, 0) << out;
  std::map<std::string, int> lines;
  for (const auto& line : hasel_test::lines_of(out)) {
    ASSERT_FALSE(line.empty());
    ASSERT_EQ(line[0], '[') << "unprefixed line: " << line;
    lines[line.substr(1, line.find(']') - 1)]++;
  }
  for (const char* s : {"launch", "recorder", "reference_generator", "sensor_acquisition",
                        "controller", "amplifier_output", "plant_simulator"}) {
    EXPECT_GT(lines[s], 0) << "no line from " << s << "\n" << out;
  }
  EXPECT_NE(out.find("run ended normally"), std::string::npos) << out;
  EXPECT_EQ(l.pids().size(), 6u);
  // Every service's summary line made it through the pipe; raw copies in the logs.
  EXPECT_NE(out.find("plant_simulator-0 summary {"), std::string::npos) << out;
  for (const char* s : {"recorder", "controller", "plant_simulator"}) {
    const std::string log =
        hasel_test::slurp((t.path / "run/logs" / (std::string(s) + ".log")).string());
    EXPECT_FALSE(log.empty()) << s;
    EXPECT_NE(log[0], '[') << s << ": the log file keeps raw lines";
  }
  EXPECT_TRUE(fs::exists(t.path / "run/sim.db"));
  EXPECT_TRUE(fs::exists(t.path / "run/cyclonedds.xml"));
  const json plan = json::parse(hasel_test::slurp((t.path / "run/launch_plan.json").string()));
  EXPECT_EQ(plan["domain_id"], 160);
}

// "containers": the recorder and one container process; every component's summary judged.
TEST(Launch, ComposedSimRunsTheLoopInOneProcess) {
  TempDir t;
  const std::string f = short_sim(t.path, 0.5, "sim-composed");
  Launch l(
      {f, "--domain", "165", "--tag", tag("launch165"), "--run-dir", (t.path / "run").string()},
      t.path);
  const auto st = l.child->wait(180);
  ASSERT_TRUE(st.has_value()) << "launcher did not end\n" << l.output();
  const std::string out = l.output();
  EXPECT_EQ(*st, 0) << out;
  const auto pids = l.pids();
  EXPECT_EQ(pids.size(), 2u) << out;
  EXPECT_TRUE(pids.count("recorder") && pids.count("loop")) << out;
  EXPECT_NE(out.find("container: 5 component(s): reference_generator"), std::string::npos) << out;
  EXPECT_NE(out.find("plant_simulator-0 summary {"), std::string::npos) << out;
  EXPECT_NE(out.find("run ended normally"), std::string::npos) << out;
  EXPECT_NE(out.find("[launch] run: health: PASS"), std::string::npos) << out;
  EXPECT_TRUE(fs::exists(t.path / "run/sim-composed.db"));
}

TEST(Launch, KilledChildStopsTheOthersAndFails) {
  TempDir t;
  const std::string f = short_sim(t.path, 60);  // far longer than the test
  Launch l(
      {f, "--domain", "161", "--tag", tag("launch161"), "--run-dir", (t.path / "run").string()},
      t.path);
  ASSERT_TRUE(l.wait_for(
      [](const std::string& o) { return o.find("[plant_simulator]") != std::string::npos; }, 90))
      << l.output();
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  const auto pids = l.pids();
  ASSERT_EQ(pids.size(), 6u) << l.output();
  ASSERT_FALSE(l.child->poll().has_value()) << l.output();
  const auto t0 = Clock::now();
  ASSERT_EQ(::kill(pids.at("controller"), SIGKILL), 0);
  const auto st = l.child->wait(30);
  const double took = std::chrono::duration<double>(Clock::now() - t0).count();
  ASSERT_TRUE(st.has_value()) << "launcher still running\n" << l.output();
  const std::string out = l.output();
  EXPECT_NE(*st, 0) << out;
  // "Quickly": no waiting for the plant's 15 s peer timeout; the others stop on SIGINT.
  EXPECT_LT(took, 10.0) << out;
  std::cout << "  launcher exited " << took << " s after the kill -9 of the controller\n";
  EXPECT_NE(out.find("controller was killed by signal 9 (SIGKILL)"), std::string::npos) << out;
  EXPECT_NE(out.find("hasel: error: controller was killed"), std::string::npos) << out;
  for (const auto& [name, pid] : pids)
    EXPECT_FALSE(alive(pid)) << name << " (pid " << pid << ") survived";
}

TEST(Launch, OnlyStartsExactlyOneService) {
  TempDir t;
  const auto dry = hasel_test::run_hasel({"launch", "sim", "--only", "controller", "--dry-run"},
                                         (t.path / "dry.log").string(), 30);
  ASSERT_EQ(dry.status, 0) << dry.output;
  const json plan = json::parse(dry.output);
  ASSERT_EQ(plan["services"].size(), 1u);
  EXPECT_EQ(plan["services"][0]["name"], "controller");
  EXPECT_TRUE(plan["services"][0]["after"].empty());

  Launch l({"sim", "--only", "controller", "--domain", "162", "--tag", tag("launch162"),
            "--run-dir", (t.path / "run").string(), "--duration", "2"},
           t.path);
  const auto st = l.child->wait(60);
  ASSERT_TRUE(st.has_value()) << l.output();
  const std::string out = l.output();
  EXPECT_EQ(*st, 0) << out;
  const auto pids = l.pids();
  ASSERT_EQ(pids.size(), 1u) << out;
  EXPECT_EQ(pids.begin()->first, "controller");
  EXPECT_NE(out.find("[controller]"), std::string::npos) << out;
  for (const char* other : {"[recorder]", "[plant_simulator]", "[sensor_acquisition]"})
    EXPECT_EQ(out.find(other), std::string::npos) << other << "\n" << out;
  EXPECT_FALSE(alive(pids.begin()->second));
}

TEST(Launch, SigintIsForwardedAndStopsEverything) {
  TempDir t;
  const std::string f = short_sim(t.path, 60);
  Launch l(
      {f, "--domain", "163", "--tag", tag("launch163"), "--run-dir", (t.path / "run").string()},
      t.path);
  ASSERT_TRUE(l.wait_for(
      [](const std::string& o) { return o.find("[plant_simulator]") != std::string::npos; }, 90))
      << l.output();
  const auto pids = l.pids();
  ASSERT_EQ(pids.size(), 6u) << l.output();
  l.child->signal(SIGINT);
  const auto st = l.child->wait(30);
  ASSERT_TRUE(st.has_value()) << l.output();
  const std::string out = l.output();
  EXPECT_EQ(*st, 128 + SIGINT) << out;
  EXPECT_NE(out.find("SIGINT received: stopping every process"), std::string::npos) << out;
  EXPECT_NE(out.find("recorder stopped"), std::string::npos) << out;
  for (const auto& [name, pid] : pids) EXPECT_FALSE(alive(pid)) << name << " survived";
}

TEST(Launch, FleetDeploymentRecordsEveryActuator) {
  TempDir t;
  const std::string f = short_sim(t.path, 0.5, "sim-fleet");
  Launch l(
      {f, "--domain", "164", "--tag", tag("launch164"), "--run-dir", (t.path / "run").string()},
      t.path);
  const auto st = l.child->wait(180);
  ASSERT_TRUE(st.has_value()) << "launcher did not end\n" << l.output();
  const std::string out = l.output();
  ASSERT_EQ(*st, 0) << out;
  // One process per service, each serving the four actuators.
  EXPECT_EQ(l.pids().size(), 6u);
  for (const char* s : {"sensor_acquisition", "controller", "amplifier_output", "plant_simulator"})
    EXPECT_NE(out.find(std::string(s) + "-0..3 summary {\"actuators\":4"), std::string::npos)
        << s << "\n"
        << out;
  EXPECT_NE(out.find("0 lost (0.0000 %)"), std::string::npos) << out;
  // Every actuator's loop is in the recording, 501 ticks each.
  for (int a : {0, 3}) {
    const auto csv = t.path / ("a" + std::to_string(a) + ".csv");
    const auto r = hasel_test::run_hasel({"export", (t.path / "run/sim-fleet.db").string(), "-o",
                                          csv.string(), "--actuator", std::to_string(a)},
                                         (t.path / "export.log").string(), 60);
    ASSERT_EQ(r.status, 0) << r.output;
    EXPECT_EQ(hasel_test::lines_of(hasel_test::slurp(csv.string())).size(), 502u)
        << a;  // header + 501
  }
}
