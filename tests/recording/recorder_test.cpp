// The recorder: configuration errors, the node without DDS, and the recorder executable
// subscribed to this test's own DDS writers (loopback, domain ids 200-219).
#include <fcntl.h>
#include <signal.h>
#include <spawn.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <fstream>
#include <set>
#include <sstream>
#include <thread>

#include "hasel/dds/dds.hpp"
#include "hasel/recording/export.hpp"
#include "hasel/recording/reader.hpp"
#include "hasel/recording/rig_topics.hpp"
#include "recorder_node.hpp"
#include "test_support.hpp"

extern char** environ;

namespace hasel::recording {
namespace {

using namespace std::chrono_literals;
using test::temp_dir;

std::string slurp(const std::filesystem::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

void write_file(const std::filesystem::path& p, const std::string& text) {
  std::ofstream(p) << text;
}

struct Child {
  pid_t pid = -1;
  // Waits up to `timeout` for exit; returns the exit code (or -signal, or -1000 on timeout).
  int wait(std::chrono::milliseconds timeout = 15s) {
    const auto end = std::chrono::steady_clock::now() + timeout;
    int status = 0;
    while (std::chrono::steady_clock::now() < end) {
      const pid_t r = waitpid(pid, &status, WNOHANG);
      if (r == pid) {
        pid = -1;
        return WIFEXITED(status) ? WEXITSTATUS(status) : -WTERMSIG(status);
      }
      std::this_thread::sleep_for(10ms);
    }
    return -1000;
  }
  ~Child() {
    if (pid > 0) {
      kill(pid, SIGKILL);
      waitpid(pid, nullptr, 0);
    }
  }
};

Child spawn_recorder(const std::vector<std::string>& args, const std::filesystem::path& out) {
  std::vector<std::string> argv_s{HASEL_RECORDER_EXE};
  argv_s.insert(argv_s.end(), args.begin(), args.end());
  std::vector<char*> argv;
  for (auto& s : argv_s) argv.push_back(s.data());
  argv.push_back(nullptr);
  posix_spawn_file_actions_t fa;
  posix_spawn_file_actions_init(&fa);
  posix_spawn_file_actions_addopen(&fa, 1, out.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
  posix_spawn_file_actions_adddup2(&fa, 1, 2);
  Child c;
  const int rc = posix_spawn(&c.pid, argv[0], &fa, nullptr, argv.data(), environ);
  posix_spawn_file_actions_destroy(&fa);
  EXPECT_EQ(rc, 0) << "posix_spawn " << argv[0];
  return c;
}

// ---- configuration ------------------------------------------------------------------------

TEST(RecorderConfig, BadKeyAndTypeNameFileAndKey) {
  const auto dir = temp_dir();
  const auto bad_key = dir / "bad_key.json";
  write_file(bad_key, R"({"domain": 3, "batchms": 10})");
  try {
    recorder::load_config_file(bad_key.string());
    FAIL();
  } catch (const recorder::ConfigError& e) {
    const std::string w = e.what();
    EXPECT_NE(w.find(bad_key.string()), std::string::npos) << w;
    EXPECT_NE(w.find("'batchms'"), std::string::npos) << w;
  }
  const auto bad_type = dir / "bad_type.json";
  write_file(bad_type, R"({"domain": "seven"})");
  try {
    recorder::load_config_file(bad_type.string());
    FAIL();
  } catch (const recorder::ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("'domain'"), std::string::npos) << e.what();
  }
  const auto good = dir / "good.json";
  write_file(good, R"({"domain": 12, "partitions": ["rig", "shadow"], "batch_ms": 10,
                       "output": "x.db", "tag": "a.b-c"})");
  const auto c = recorder::load_config_file(good.string());
  EXPECT_EQ(c.domain, 12u);
  EXPECT_EQ(c.partitions, (std::vector<std::string>{"rig", "shadow"}));
  EXPECT_EQ(c.batch_ms, 10);
  EXPECT_THROW(recorder::load_config_file((dir / "none.json").string()), recorder::ConfigError);
}

TEST(RecorderExe, HelpAndBadConfigExitCodes) {
  const auto dir = temp_dir();
  {
    Child c = spawn_recorder({"--help"}, dir / "help.txt");
    EXPECT_EQ(c.wait(), 0);
    EXPECT_NE(slurp(dir / "help.txt").find("--partition"), std::string::npos);
  }
  const auto bad = dir / "bad.json";
  write_file(bad, R"({"heartbeat_ms": -5})");
  Child c =
      spawn_recorder({"--config", bad.string(), "-o", (dir / "r.db").string()}, dir / "bad.txt");
  EXPECT_EQ(c.wait(), 2);
  const std::string err = slurp(dir / "bad.txt");
  EXPECT_NE(err.find(bad.string()), std::string::npos) << err;
  EXPECT_NE(err.find("'heartbeat_ms'"), std::string::npos) << err;
  EXPECT_FALSE(std::filesystem::exists(dir / "r.db"));
}

// ---- the node without DDS -------------------------------------------------------------------

TEST(RecorderNode, RecordsCountsLossAndRunConfigsWithoutDds) {
  const auto dir = temp_dir();
  write_file(dir / "run.json", R"({"run_id": "bench-1", "plant": {"load_mass_kg": 0.06}})");
  recorder::RecorderConfig cfg;
  cfg.output = (dir / "node.db").string();
  cfg.run_config_files = {(dir / "run.json").string()};
  recorder::RecorderNode node(cfg);
  const size_t mi = *rig_topic_index("hasel/eng/measurement");
  const size_t ri = *rig_topic_index("hasel/sys/run_config");
  for (uint64_t s = 0; s < 50; ++s) {
    if (s == 7 || s == 8) continue;
    const auto m = test::measurement(0, s, int64_t(s) * 1000, 0.0);
    node.on_sample(mi, &m, 11, 0);
  }
  auto rc = test::zeroed<msg::RunConfig>();
  std::strcpy(rc.run_id, "bench-1");
  std::strcpy(rc.service, "controller");
  std::strcpy(rc.config_json, R"({"gain": 1})");
  node.on_sample(ri, &rc, 12, 0);
  EXPECT_EQ(node.losses().total_lost(), 2u);
  EXPECT_NE(node.status_line().find("2 lost"), std::string::npos) << node.status_line();
  node.close();
  EXPECT_NE(node.final_report().find("hasel/eng/measurement"), std::string::npos);

  RecordingReader r(cfg.output);
  EXPECT_EQ(r.count("hasel/eng/measurement"), 48);
  EXPECT_EQ(r.count("hasel/sys/run_config"), 1);
  const auto cfgs = r.run_configs();
  ASSERT_EQ(cfgs.size(), 2u);
  EXPECT_EQ(cfgs[0].origin, "file:" + (dir / "run.json").string());
  EXPECT_EQ(cfgs[0].run_id, "bench-1");
  EXPECT_EQ(cfgs[1].origin, "dds");
  EXPECT_EQ(cfgs[1].service, "controller");
  const auto l = r.losses();
  ASSERT_EQ(l.size(), 2u);
  uint64_t lost = 0;
  for (const auto& s : l) lost += s.lost;
  EXPECT_EQ(lost, 2u);
  EXPECT_EQ(r.meta().at("recorder.partitions"), "sim");
}

TEST(RecorderNode, StoresTheRunConfigAndTheFilesItNames) {
  const auto dir = temp_dir();
  std::filesystem::create_directories(dir / "scenarios");
  std::filesystem::create_directories(dir / "models");
  write_file(dir / "models" / "m.json", R"({"schema": "hasel-model/1", "params": {}})");
  write_file(dir / "scenarios" / "s.json",
             R"({"schema": "hasel-scenario/1", "plant": {"model_file": "../models/m.json"}})");
  write_file(dir / "ctl.json", R"({"schema": "hasel-controller/1", "name": "c"})");
  write_file(dir / "rig.json", R"({"schema": "hasel-services/1", "scenario": "scenarios/s.json",
                                   "controller_file": "ctl.json", "plant_simulator": {"model": "models/m.json"}})");
  recorder::RecorderConfig cfg;
  cfg.output = (dir / "files.db").string();
  cfg.run_config_files = {(dir / "rig.json").string()};
  {
    recorder::RecorderNode node(cfg);
    node.close();
  }
  RecordingReader r(cfg.output);
  const auto files = r.files();
  ASSERT_EQ(files.size(), 4u);  // the model once, though named twice
  EXPECT_EQ(files[0].role, "run_config");
  EXPECT_EQ(files[1].role, "scenario");
  EXPECT_EQ(files[2].role, "model");
  EXPECT_EQ(files[2].path, (dir / "models" / "m.json").string());
  EXPECT_EQ(files[2].content, R"({"schema": "hasel-model/1", "params": {}})");
  EXPECT_EQ(files[3].role, "controller");

  // A named file that is missing is an error naming the file and the key.
  write_file(dir / "bad.json", R"({"scenario": "nope.json"})");
  cfg.output = (dir / "bad.db").string();
  cfg.run_config_files = {(dir / "bad.json").string()};
  try {
    recorder::RecorderNode node(cfg);
    FAIL() << "no error";
  } catch (const recorder::ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("bad.json: key 'scenario'"), std::string::npos)
        << e.what();
  }
}

// ---- end to end over DDS ----------------------------------------------------------------------

TEST(RecorderExe, EndToEndCountsZeroLossThenGaps) {
  using namespace hasel::dds;
  const auto dir = temp_dir();
  const auto db = dir / "e2e.db";
  const std::string tag = "hasel-rec-e2e-" + std::to_string(getpid());
  write_file(dir / "run.json", R"({"run_id": "e2e", "description": "recorder test"})");
  Child rec = spawn_recorder(
      {"--domain", std::to_string(test::kRecorderEndToEnd), "--tag", tag, "-o", db.string(),
       "--status-ms", "200", "--run-config", (dir / "run.json").string()},
      dir / "recorder.txt");

  LoopbackOptions net;
  net.tag = tag;
  auto pp = make_loopback_participant(test::kRecorderEndToEnd, net);
  Topic<msg::Measurement> meas_t(pp);
  Topic<msg::SimTruth> truth_t(pp);
  Topic<msg::DacCommand> dac_t(pp);
  Topic<msg::RunConfig> cfg_t(pp);
  Topic<msg::Heartbeat> hb_t(pp);
  DataWriter<msg::Measurement> meas(pp, meas_t, topic_qos<msg::Measurement>("sim"));
  DataWriter<msg::SimTruth> truth(pp, truth_t, topic_qos<msg::SimTruth>("sim"));
  DataWriter<msg::DacCommand> dac(pp, dac_t, topic_qos<msg::DacCommand>("sim"));
  DataWriter<msg::RunConfig> cfg(pp, cfg_t, topic_qos<msg::RunConfig>());
  DataReader<msg::Heartbeat> hb(pp, hb_t, topic_qos<msg::Heartbeat>());

  // RunConfig before the recorder matched: transient-local must still deliver it.
  auto rc = test::zeroed<msg::RunConfig>();
  set_string(rc.run_id, "e2e");
  set_string(rc.service, "plant_simulator");
  set_string(rc.config_json, R"({"plant": {"load_mass_kg": 0.06}})");
  cfg.write(rc);

  ASSERT_TRUE(meas.wait_for_readers(1, 20s)) << slurp(dir / "recorder.txt");
  ASSERT_TRUE(truth.wait_for_readers(1, 10s));
  ASSERT_TRUE(dac.wait_for_readers(1, 10s));
  ASSERT_TRUE(hb.wait_for_writers(1, 10s));
  std::this_thread::sleep_for(500ms);  // discovery is asymmetric: let the recorder match us

  constexpr uint64_t kN = 1000;
  const std::set<uint64_t> dropped{10, 11, 200, 450, 999};  // never written (actuator 2)
  const int64_t t0 = 1'000'000'000;
  const auto start = std::chrono::steady_clock::now();
  for (uint64_t k = 0; k < kN; ++k) {
    const int64_t t = t0 + int64_t(k) * 1'000'000;
    meas.write(test::measurement(1, k, t, 1e-5 * k));
    if (!dropped.count(k)) meas.write(test::measurement(2, k, t, 2e-5 * k));
    truth.write(test::truth(1, k, t, 0.5 * k));
    if (k % 10 == 0) {
      auto d = test::zeroed<msg::DacCommand>();
      d.actuator_id = 1;
      d.seq = k / 10;
      d.sample_time_ns = t;
      d.dac_V = 0.001 * k;
      dac.write(d);
    }
    if (k % 20 == 19) std::this_thread::sleep_for(1ms);  // ~20 samples per ms: a 1 kHz rig x 20
  }
  const double write_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  const uint64_t written = kN + (kN - dropped.size()) + kN + kN / 10;
  std::printf("e2e: wrote %llu samples in %.3f s (%.0f/s)\n",
              static_cast<unsigned long long>(written), write_s, written / write_s);
  std::this_thread::sleep_for(400ms);
  ASSERT_EQ(kill(rec.pid, SIGTERM), 0);
  EXPECT_EQ(rec.wait(), 0);
  const std::string out = slurp(dir / "recorder.txt");
  std::printf("%s", out.c_str());
  EXPECT_NE(out.find("losses"), std::string::npos) << out;
  EXPECT_NE(out.find("recorder: "), std::string::npos) << out;

  RecordingReader r(db.string());
  EXPECT_EQ(r.meta().at("clean_shutdown"), "1");
  EXPECT_EQ(r.count("hasel/eng/measurement", 1), int64_t(kN));
  EXPECT_EQ(r.count("hasel/eng/measurement", 2), int64_t(kN - dropped.size()));
  EXPECT_EQ(r.count("hasel/sim/truth", 1), int64_t(kN));
  EXPECT_EQ(r.count("hasel/dev/dac_command", 1), int64_t(kN / 10));
  EXPECT_EQ(r.count("hasel/sys/run_config"), 1);
  EXPECT_GE(r.count("hasel/sys/heartbeat"), 1);  // its own
  uint64_t lost_1 = 0, lost_2 = 0, lost_other = 0;
  for (const auto& s : r.losses()) {
    if (s.topic == "hasel/eng/measurement" && s.key == "actuator_id=1")
      lost_1 += s.lost;
    else if (s.topic == "hasel/eng/measurement" && s.key == "actuator_id=2")
      lost_2 += s.lost;
    else
      lost_other += s.lost;
  }
  EXPECT_EQ(lost_1, 0u);
  EXPECT_EQ(lost_other, 0u);
  // 999 is the last sample: a gap at the end is invisible to sequence counting.
  EXPECT_EQ(lost_2, 4u);
  EXPECT_NE(out.find("4 lost"), std::string::npos) << out;
  const auto cfgs = r.run_configs();
  ASSERT_EQ(cfgs.size(), 2u);  // the --run-config file and the DDS sample

  ExportOptions o;
  o.actuator = 1;
  const auto ex = export_experiment(db.string(), o);
  EXPECT_EQ(ex.experiment.rows(), kN);
  EXPECT_EQ(ex.v_source, "SimTruth.v_applied_V");
}

TEST(RecorderExe, KilledThenRestartedContinuesTheRunInASegmentAndExportReportsTheGap) {
  using namespace hasel::dds;
  const auto dir = temp_dir();
  const auto db = dir / "run.db";
  const std::string tag = "hasel-rec-restart-" + std::to_string(getpid());
  const std::vector<std::string> args{"--domain",    std::to_string(test::kRecorderRestart),
                                      "--tag",       tag,
                                      "-o",          db.string(),
                                      "--status-ms", "0",
                                      "--batch-ms",  "20"};
  LoopbackOptions net;
  net.tag = tag;
  auto pp = make_loopback_participant(test::kRecorderRestart, net);
  Topic<msg::Measurement> meas_t(pp);
  Topic<msg::SimTruth> truth_t(pp);
  Topic<msg::Heartbeat> hb_t(pp);
  DataWriter<msg::Measurement> meas(pp, meas_t, topic_qos<msg::Measurement>("sim"));
  DataWriter<msg::SimTruth> truth(pp, truth_t, topic_qos<msg::SimTruth>("sim"));
  DataReader<msg::Heartbeat> hb(pp, hb_t, topic_qos<msg::Heartbeat>());
  // Until a heartbeat of the recorder process `pid` came (then it has matched us too).
  const auto wait_for_recorder = [&](pid_t pid) {
    const auto end = std::chrono::steady_clock::now() + 20s;
    while (std::chrono::steady_clock::now() < end) {
      for (const auto& h : hb.take()) {
        if (h.pid == pid) return true;
      }
      std::this_thread::sleep_for(10ms);
    }
    return false;
  };
  const int64_t t0 = 2'000'000'000;
  const auto write = [&](uint64_t from, uint64_t to) {  // one sample per ms
    for (uint64_t k = from; k < to; ++k) {
      const int64_t t = t0 + int64_t(k) * 1'000'000;
      meas.write(test::measurement(1, k, t, 1e-5 * k));
      truth.write(test::truth(1, k, t, 0.5 * k));
      std::this_thread::sleep_for(1ms);
    }
  };

  Child rec1 = spawn_recorder(args, dir / "recorder1.txt");
  ASSERT_TRUE(wait_for_recorder(rec1.pid)) << slurp(dir / "recorder1.txt");
  std::this_thread::sleep_for(500ms);  // discovery is asymmetric: let the recorder match us
  write(0, 500);
  std::this_thread::sleep_for(300ms);  // committed batches
  ASSERT_EQ(kill(rec1.pid, SIGKILL), 0);
  EXPECT_EQ(rec1.wait(), -SIGKILL);
  write(500, 700);  // no recorder: never recorded

  std::vector<std::string> again = args;
  again.push_back("--continue");
  Child rec2 = spawn_recorder(again, dir / "recorder2.txt");
  ASSERT_TRUE(wait_for_recorder(rec2.pid)) << slurp(dir / "recorder2.txt");
  std::this_thread::sleep_for(500ms);
  write(700, 1000);
  std::this_thread::sleep_for(400ms);
  ASSERT_EQ(kill(rec2.pid, SIGTERM), 0);
  EXPECT_EQ(rec2.wait(), 0) << slurp(dir / "recorder2.txt");
  EXPECT_NE(slurp(dir / "recorder2.txt").find("segment 2 of the run of"), std::string::npos)
      << slurp(dir / "recorder2.txt");

  // Segment 1 as the killed recorder left it, segment 2 beside it naming it.
  const auto seg2 = dir / "run.seg2.db";
  ASSERT_TRUE(std::filesystem::exists(seg2));
  RecordingReader r1(db.string()), r2(seg2.string());
  EXPECT_EQ(r1.meta().count("clean_shutdown"), 0u);
  EXPECT_EQ(r2.meta().at("segment"), "2");
  EXPECT_EQ(r2.meta().at("previous_segment"), "run.db");
  EXPECT_EQ(r2.meta().at("clean_shutdown"), "1");
  const auto s1 = r1.columns("hasel/eng/measurement", {"seq", "sample_time_ns"}, 1);
  const auto s2 = r2.columns("hasel/eng/measurement", {"seq", "sample_time_ns"}, 1);
  ASSERT_FALSE(s1[0].empty());
  ASSERT_FALSE(s2[0].empty());
  const auto last1 = static_cast<uint64_t>(s1[0].back());
  const auto first2 = static_cast<uint64_t>(s2[0].front());
  EXPECT_LE(last1, 499u);   // what segment 1 holds ends before the recorder was killed
  EXPECT_GE(first2, 700u);  // segment 2 starts after the restart
  uint64_t lost_inside = 0;
  for (const auto* r : {&r1, &r2}) {
    for (const auto& st : r->losses())
      if (st.topic == "hasel/eng/measurement") lost_inside += st.lost;
  }

  const ExportResult ex = export_experiment(db.string());
  std::string gap_warning;
  for (const auto& w : ex.warnings) {
    if (w.find("continues") != std::string::npos) gap_warning = w;
  }
  ASSERT_FALSE(gap_warning.empty());
  const std::string range = std::to_string(static_cast<long long>(s1[1].back())) + ".." +
                            std::to_string(static_cast<long long>(s2[1].front()));
  EXPECT_NE(gap_warning.find("sample_time_ns " + range), std::string::npos) << gap_warning;
  const uint64_t missing = first2 - last1 - 1;
  EXPECT_NE(gap_warning.find(std::to_string(missing) + " Measurement rows missing (seq " +
                             std::to_string(last1 + 1) + ".." + std::to_string(first2 - 1) + ")"),
            std::string::npos)
      << gap_warning;
  const auto& gaps = ex.experiment.meta["segment_gaps"];
  ASSERT_EQ(gaps.size(), 1u);
  EXPECT_EQ(gaps[0]["measurement_rows_missing"].get<uint64_t>(), missing);
  EXPECT_EQ(gaps[0]["last_sample_time_ns"].get<int64_t>(), static_cast<int64_t>(s1[1].back()));
  EXPECT_EQ(gaps[0]["first_sample_time_ns"].get<int64_t>(), static_cast<int64_t>(s2[1].front()));
  // One experiment over both segments: every row either exported or counted missing.
  const uint64_t span =
      static_cast<uint64_t>(s2[0].back()) - static_cast<uint64_t>(s1[0].front()) + 1;
  EXPECT_EQ(ex.experiment.rows() + missing + lost_inside, span);
  EXPECT_EQ(ex.experiment.meta["recorded_lost_samples"].get<uint64_t>(), missing + lost_inside);
  EXPECT_TRUE(ex.experiment.meta["clean_shutdown"].get<bool>());
  const auto& t = ex.experiment.column("t_s");
  for (size_t i = 1; i < t.size(); ++i) ASSERT_GT(t[i], t[i - 1]) << "row " << i;
  EXPECT_NEAR(t.back(), (s2[1].back() - s1[1].front()) * 1e-9, 1e-9);

  // The run's recording is complete now: a further --continue is refused, naming the file.
  Child rec3 = spawn_recorder(again, dir / "recorder3.txt");
  EXPECT_EQ(rec3.wait(), 2);
  EXPECT_NE(slurp(dir / "recorder3.txt").find("run.seg2.db: closed cleanly"), std::string::npos)
      << slurp(dir / "recorder3.txt");
}

}  // namespace
}  // namespace hasel::recording
