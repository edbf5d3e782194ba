// The recording's part of the run health verdict (tools/hasel run_health.hpp), on recordings
// written here: losses judged per topic with the topics the run's services write, and the
// tracking error judged only where the run's scenario has a reference, with the scenario's own
// metrics settings.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>

#include "hasel/dds/topics.hpp"
#include "hasel/deploy/process.hpp"
#include "hasel/recording/loss.hpp"
#include "hasel/recording/rig_topics.hpp"
#include "hasel/recording/writer.hpp"
#include "run_health.hpp"

namespace hasel::cli {
namespace {

namespace fs = std::filesystem;
using namespace hasel::recording;

template <typename T>
T zeroed() {
  T s;
  std::memset(&s, 0, sizeof s);
  return s;
}

fs::path temp_dir() {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  auto d = fs::temp_directory_path() /
           ("hasel-runhealth-" + std::to_string(getpid()) + "-" + info->name());
  fs::remove_all(d);
  fs::create_directories(d);
  return d;
}

// 2 s of a lockstep run at 1 kHz (sample times k ms, k = 1..2000): q_ref ramps to 2 mm over
// 0.5 s and holds; the stroke follows it except for a 1 mm error over 0.5..1.0 s (the
// settling after the ramp). with_reference false: no Reference row. command_from > 0: a
// VoltageCommand from sample command_from on and a Reference from reference_from on (a
// real-time run: the controller's first command comes after the first Measurements).
std::string make_run(const fs::path& dir, bool with_reference, int command_from = 0,
                     int reference_from = 1) {
  const std::string db = (dir / "run.db").string();
  RecordingWriter w(db, rig_topic_schemas());
  LossCounter losses;
  const auto put = [&](auto s) {
    using T = decltype(s);
    const size_t i = *rig_topic_index(dds::TopicTraits<T>::name);
    w.append(i, encode_rig_sample(i, &s), 1, 0, "sim");
    losses.observe(std::string(dds::TopicTraits<T>::name), 1, rig_instance_key(i, &s), s.seq);
  };
  for (int k = 1; k <= 2000; ++k) {
    const double t = k * 1e-3;
    const double qr = t < 0.5 ? 0.004 * t : 0.002;
    const double q = qr + (t >= 0.5 && t < 1.0 ? 1e-3 : 0.0);
    const int64_t ns = int64_t(k) * 1000000;
    auto m = zeroed<msg::Measurement>();
    m.seq = k - 1;
    m.sample_time_ns = m.source_time_ns = ns;
    m.q_m = q;
    put(m);
    auto s = zeroed<msg::SimTruth>();
    s.seq = k - 1;
    s.sample_time_ns = s.source_time_ns = ns;
    s.q_m = q;
    s.v_applied_V = 1000;
    put(s);
    if (command_from > 0 && k >= command_from) {
      auto c = zeroed<msg::VoltageCommand>();
      c.seq = k - command_from;
      c.sample_time_ns = c.source_time_ns = ns;
      c.v_cmd_V = 1000;
      put(c);
    }
    if (with_reference && k >= reference_from) {
      auto r = zeroed<msg::Reference>();
      r.seq = k - reference_from;
      r.sample_time_ns = r.source_time_ns = ns;
      r.q_ref_m = qr;
      put(r);
    }
  }
  w.set_losses(losses.streams());
  w.close();
  return db;
}

std::string scenario(const fs::path& dir, const std::string& reference,
                     const std::string& metrics) {
  const std::string p = (dir / "scenario.json").string();
  std::ofstream(p) << R"({"schema": "hasel-scenario/1", "name": "t", "reference": )" << reference
                   << (metrics.empty() ? "" : R"(, "metrics": )" + metrics) << "}";
  return p;
}

const char* kRamp =
    R"([{"type": "ramp", "to_m": 0.002, "duration_s": 0.5}, {"type": "hold", "duration_s": 1.5}])";

RecordingScope scope_of(const std::string& db, const std::string& sc) {
  RecordingScope s;
  s.db = db;
  s.partition = "sim";
  s.scenario = sc;
  return s;
}

TEST(RunHealth, TrackingUsesTheScenariosOwnMetricsSettings) {
  const auto dir = temp_dir();
  const std::string db = make_run(dir, true);
  const deploy::HealthThresholds t;
  // From the end of the ramp (the default), the settling error is in the RMS: 0.58 mm.
  deploy::Verdict v;
  judge_recording(v, scope_of(db, scenario(dir, kRamp, "")), t);
  EXPECT_FALSE(v.pass());
  // The scenario tracks from 1 s: the run is within 0.2 mm.
  deploy::Verdict w;
  judge_recording(w, scope_of(db, scenario(dir, kRamp, R"({"track_start_s": 1.0})")), t);
  EXPECT_TRUE(w.pass()) << w.to_json().dump();
  bool tracked = false;
  for (const auto& c : w.checks()) tracked = tracked || c.what == "tracking RMS error";
  EXPECT_TRUE(tracked);
}

// A real-time export begins with the first Measurement; its first rows have no command (and
// no reference) yet, NaN in v_cmd_V and q_ref_m. The tracking check judges the rows where both
// exist: finite, and within the threshold as the same run with every row commanded.
TEST(RunHealth, TrackingJudgesOnlyTheRowsWithACommand) {
  const auto dir = temp_dir();
  const std::string db = make_run(dir, true, 100, 30);
  const std::string sc = scenario(dir, kRamp, R"({"track_start_s": 0.0})");
  deploy::Verdict v;
  judge_recording(v, scope_of(db, sc), {});
  double rms = -1;
  for (const auto& c : v.checks()) {
    if (c.what == "tracking RMS error") rms = c.value;
  }
  ASSERT_GE(rms, 0) << v.to_json().dump();
  EXPECT_TRUE(std::isfinite(rms)) << v.to_json().dump();
  // Rows 100..2000: the 1 mm error over 0.5..1.0 s, 501 of 1901 rows: sqrt(501/1901) mm.
  EXPECT_NEAR(rms, 1e-3 * std::sqrt(501.0 / 1901.0), 1e-6) << v.to_json().dump();
  // rows_with_command: from the first row with both; a later gap in either is kept.
  io::Experiment e;
  e.columns = {"t_s", "v_cmd_V", "q_ref_m"};
  e.values = {{0, 1, 2, 3, 4}, {NAN, 1, 2, NAN, 4}, {0, NAN, 2, 3, 4}};
  const io::Experiment r = rows_with_command(e);
  ASSERT_EQ(r.rows(), 3u);
  EXPECT_EQ(r.column("t_s"), (std::vector<double>{2, 3, 4}));
  EXPECT_TRUE(std::isnan(r.column("v_cmd_V")[1]));
}

TEST(RunHealth, ARunWithAReferenceButNoReferenceRowsFails) {
  const auto dir = temp_dir();
  const std::string db = make_run(dir, false);
  deploy::Verdict v;
  judge_recording(v, scope_of(db, scenario(dir, kRamp, "")), {});
  EXPECT_FALSE(v.pass());
  EXPECT_NE(v.to_json()["missing"].dump().find("the run has a reference"), std::string::npos)
      << v.to_json().dump();
}

TEST(RunHealth, NoTrackingCheckWhereTheRunHasNoReference) {
  const auto dir = temp_dir();
  const std::string db = make_run(dir, true);
  RecordingScope s = scope_of(db, "");
  s.reference = false;  // no reference generator in the run
  deploy::Verdict v;
  judge_recording(v, s, {});
  for (const auto& c : v.checks()) EXPECT_EQ(c.what.find("tracking"), std::string::npos) << c.what;
  EXPECT_TRUE(v.pass()) << v.to_json().dump();
}

TEST(RunHealth, LossesPerTopicAndTopicsWithoutRows) {
  const auto dir = temp_dir();
  const std::string db = make_run(dir, true);
  RecordingScope s = scope_of(db, scenario(dir, kRamp, R"({"track_start_s": 1.0})"));
  s.expected_topics = topics_written_by("reference_generator");  // reference and heartbeat
  deploy::Verdict v;
  judge_recording(v, s, {});
  EXPECT_FALSE(v.pass());  // no heartbeat row
  bool named = false;
  for (const auto& l : v.lines("run"))
    named = named || l.find("hasel/sys/heartbeat (no row recorded)") != std::string::npos;
  EXPECT_TRUE(named) << v.to_json().dump();
  // Per topic: one check for each recorded topic.
  size_t per_topic = 0;
  for (const auto& c : v.checks()) per_topic += c.what.rfind("recorder lost samples of", 0) == 0;
  EXPECT_EQ(per_topic, 4u);  // measurement, truth, reference; heartbeat (none)
}

TEST(RunHealth, TopicLossesCountGapsAndTheHeadOfStreams) {
  StreamStats a;
  a.topic = "hasel/eng/measurement";
  a.first_seq = 3;  // 3 written before the first recorded one
  a.received = 90;
  a.lost = 7;
  StreamStats b = a;
  b.key = "actuator_id=1";
  b.first_seq = 0;
  b.lost = 0;
  StreamStats hb = a;
  hb.topic = "hasel/sys/heartbeat";
  hb.first_seq = 2;  // STARTING superseded before the recorder matched: not lost
  hb.lost = 1;
  std::vector<TopicSchema> topics(2);
  topics[0].topic = "hasel/eng/measurement";
  topics[0].profile = "control_stream";
  topics[1].topic = "hasel/sys/heartbeat";
  topics[1].profile = "status";
  const auto l = topic_losses({a, b, hb}, streamed_topics(topics));
  ASSERT_EQ(l.size(), 2u);
  EXPECT_EQ(l[0].topic, "hasel/eng/measurement");
  EXPECT_EQ(l[0].lost, 10u);
  EXPECT_EQ(l[0].received, 180u);
  EXPECT_EQ(l[1].lost, 1u);
}

// A container's log holds every component's summary: with a kind, the last summary of an
// instance of that kind (plant_simulator, plant_simulator-3), never another kind's; without,
// the last of any; a line whose JSON does not parse is passed over.
TEST(RunHealth, SummaryInLogPicksTheInstanceOfItsKind) {
  const fs::path log = fs::temp_directory_path() / ("hasel_summary_" + std::to_string(getpid()));
  std::ofstream(log) << "controller summary {\"who\":\"controller-old\"}\n"
                     << "plant_simulator-3 summary {\"who\":\"plant\"}\n"
                     << "plant_simulator_extra summary {\"who\":\"not a plant\"}\n"
                     << "controller summary {\"who\":\"controller\"}\n";
  EXPECT_EQ(deploy::summary_in_log(log.string())["who"], "controller");
  EXPECT_EQ(deploy::summary_in_log(log.string(), "plant_simulator")["who"], "plant");
  EXPECT_EQ(deploy::summary_in_log(log.string(), "controller")["who"], "controller");
  EXPECT_TRUE(deploy::summary_in_log(log.string(), "recorder").is_null());
  // A summary line cut short (no valid JSON): the one before it.
  std::ofstream(log, std::ios::app) << "controller summary {\"who\": \n";
  EXPECT_EQ(deploy::summary_in_log(log.string(), "controller")["who"], "controller");
  fs::remove(log);
}

}  // namespace
}  // namespace hasel::cli
