// The run health verdict (hasel/deploy/health.hpp): thresholds parsed and validated from a
// `health` section, and the checks of service summaries, recorder losses and tracking error.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>

#include "hasel/deploy/health.hpp"
#include "hasel/service/args.hpp"
#include "hasel/service/config.hpp"

namespace {

using hasel::deploy::HealthConfigError;
using hasel::deploy::HealthThresholds;
using hasel::deploy::parse_health;
using hasel::deploy::Verdict;
using nlohmann::json;

// A real-time amplifier summary as amplifier_output prints it; the trips in force at exit
// began `before_end_s` before the run's end (3 ms: the end of the commands).
json amp_summary(int misses, int count, int trips, int at_exit, int stale,
                 double before_end_s = 0.003) {
  return {{"mode", "realtime"},
          {"watchdog_trips", trips},
          {"watchdog_at_exit", at_exit},
          {"watchdog_at_exit_before_end_s", std::vector<double>(at_exit, before_end_s)},
          {"rejected_time", stale},
          {"schedule_lateness", {{"count", count}, {"deadline_misses", misses}, {"p50_us", 3.0}}}};
}

TEST(Health, DefaultsWhenAbsent) {
  const HealthThresholds t = hasel::deploy::health_of(json{{"mode", "lockstep"}});
  EXPECT_DOUBLE_EQ(t.max_deadline_miss_fraction, 0.01);
  EXPECT_EQ(t.max_watchdog_trips, 0u);
  EXPECT_EQ(t.max_stale_commands, 0u);
  EXPECT_DOUBLE_EQ(t.max_recorder_lost_fraction, 0.01);
  EXPECT_DOUBLE_EQ(t.max_tracking_rms_m, 0.2e-3);
  EXPECT_EQ(t.max_security_refusals, 0u);
  EXPECT_TRUE(t.enforce);
}

TEST(Health, ParsesEveryKey) {
  const HealthThresholds t = parse_health(json{{"max_deadline_miss_fraction", 0.05},
                                               {"max_watchdog_trips", 3},
                                               {"max_stale_commands", 2},
                                               {"max_recorder_lost_fraction", 0.1},
                                               {"max_tracking_rms_m", 1e-3},
                                               {"max_security_refusals", 4},
                                               {"enforce", false}});
  EXPECT_DOUBLE_EQ(t.max_deadline_miss_fraction, 0.05);
  EXPECT_EQ(t.max_watchdog_trips, 3u);
  EXPECT_EQ(t.max_stale_commands, 2u);
  EXPECT_DOUBLE_EQ(t.max_recorder_lost_fraction, 0.1);
  EXPECT_DOUBLE_EQ(t.max_tracking_rms_m, 1e-3);
  EXPECT_EQ(t.max_security_refusals, 4u);
  EXPECT_FALSE(t.enforce);
}

TEST(Health, RejectsBadKeysNamingThem) {
  const auto key_of = [](const json& j) {
    try {
      parse_health(j);
    } catch (const HealthConfigError& e) {
      return e.key();
    }
    return std::string("(accepted)");
  };
  EXPECT_EQ(key_of(json{{"max_watchdog_trip", 1}}), "max_watchdog_trip");  // typo
  EXPECT_EQ(key_of(json{{"max_watchdog_trips", -1}}), "max_watchdog_trips");
  EXPECT_EQ(key_of(json{{"max_watchdog_trips", 1.5}}), "max_watchdog_trips");
  EXPECT_EQ(key_of(json{{"max_recorder_lost_fraction", "0"}}), "max_recorder_lost_fraction");
  EXPECT_EQ(key_of(json{{"max_recorder_lost_fraction", 2}}), "max_recorder_lost_fraction");
  EXPECT_EQ(key_of(json{{"max_recorder_lost", 0}}), "max_recorder_lost");  // not a key
  EXPECT_EQ(key_of(json{{"max_deadline_miss_fraction", 1.5}}), "max_deadline_miss_fraction");
  EXPECT_EQ(key_of(json{{"max_deadline_miss_fraction", -0.1}}), "max_deadline_miss_fraction");
  EXPECT_EQ(key_of(json{{"max_tracking_rms_m", 1e300}}), "max_tracking_rms_m");
  EXPECT_EQ(key_of(json{{"enforce", 1}}), "enforce");
  EXPECT_EQ(key_of(json{{"max_security_refusals", -1}}), "max_security_refusals");
  EXPECT_EQ(key_of(json::array()), "");
  try {
    parse_health(json{{"max_stale", 0}});
    FAIL() << "accepted";
  } catch (const HealthConfigError& e) {
    EXPECT_NE(std::string(e.what()).find("key 'health.max_stale': unknown key"), std::string::npos)
        << e.what();
  }
}

TEST(Health, HealthySummaryPasses) {
  const HealthThresholds t;
  Verdict v;
  v.add_summary("amplifier_output-0", amp_summary(5, 1000, 0, 0, 0), t);  // 0.5 % misses
  v.add_recorder_losses({{"hasel/eng/measurement", 5, 995}}, {}, t);      // 0.5 %: within 1 %
  v.add_tracking_rms(31e-6, t);
  EXPECT_TRUE(v.pass());
  EXPECT_EQ(v.checks().size(), 5u);  // misses, trips, stale, lost, tracking
  EXPECT_EQ(v.lines("rig").size(), 1u);
  EXPECT_NE(v.lines("rig")[0].find("health: PASS"), std::string::npos);
  EXPECT_TRUE(v.to_json()["pass"].get<bool>());
}

TEST(Health, EachExceededFigureFailsAndIsNamed) {
  const HealthThresholds t;
  struct Case {
    const char* name;
    json summary;
    uint64_t lost;
    double rms;
    const char* named;
  } cases[] = {
      {"deadline", amp_summary(20, 1000, 0, 0, 0), 0, 1e-5, "schedule_lateness deadline misses"},
      {"watchdog", amp_summary(0, 1000, 2, 1, 0), 0, 1e-5, "watchdog trips"},
      {"stale", amp_summary(0, 1000, 0, 0, 1), 0, 1e-5, "stale commands"},
      {"recorder", amp_summary(0, 1000, 0, 0, 0), 11, 1e-5, "recorder lost samples"},
      {"tracking", amp_summary(0, 1000, 0, 0, 0), 0, 4e-3, "tracking RMS error"},
      {"tracking NaN", amp_summary(0, 1000, 0, 0, 0), 0, NAN, "tracking RMS error"},
  };
  for (const auto& c : cases) {
    Verdict v;
    v.add_summary("amplifier_output-0", c.summary, t);
    v.add_recorder_losses({{"hasel/eng/measurement", c.lost, 1000 - c.lost}}, {},
                          t);  // 11 of 1000 > 1 %
    v.add_tracking_rms(c.rms, t);
    EXPECT_FALSE(v.pass()) << c.name;
    const auto lines = v.lines("rig");
    ASSERT_EQ(lines.size(), 2u) << c.name;  // FAIL + the one figure
    EXPECT_NE(lines[0].find("health: FAIL"), std::string::npos) << c.name;
    EXPECT_NE(lines[1].find(c.named), std::string::npos) << c.name << ": " << lines[1];
    EXPECT_EQ(v.to_json()["exceeded"].size(), 1u) << c.name;
  }
}

TEST(Health, TripInForceAtExitIsTheEndNotAFault) {
  const HealthThresholds t;
  Verdict v;
  v.add_summary("amplifier_output-0", amp_summary(0, 1000, 1, 1, 0), t);
  EXPECT_TRUE(v.pass());
}

// An e-stop passes or fails nothing by itself; the verdict says it happened, under the verdict
// line whether the run passed or failed, and in the JSON.
TEST(Health, AnEStopIsNotedUnderTheVerdict) {
  const HealthThresholds t;
  json stopped = amp_summary(0, 1000, 0, 0, 0);
  stopped["estop"] = true;
  Verdict v;
  v.add_summary("amplifier_output-0", stopped, t);
  EXPECT_TRUE(v.pass());
  ASSERT_EQ(v.lines("rig").size(), 2u);
  EXPECT_NE(v.lines("rig")[1].find("note: amplifier_output-0 was e-stopped"), std::string::npos)
      << v.lines("rig")[1];
  ASSERT_EQ(v.to_json()["notes"].size(), 1u);
  v.add_tracking_rms(1e-3, t);
  EXPECT_FALSE(v.pass());
  const auto lines = v.lines("rig");
  ASSERT_EQ(lines.size(), 3u);
  EXPECT_NE(lines[0].find("FAIL"), std::string::npos);
  EXPECT_NE(lines[1].find("note: amplifier_output-0 was e-stopped"), std::string::npos);
  EXPECT_NE(lines[2].find("tracking RMS error"), std::string::npos);
  // Not stopped: no note, no "notes" key.
  stopped["estop"] = false;
  Verdict w;
  w.add_summary("amplifier_output-0", stopped, t);
  EXPECT_EQ(w.lines("rig").size(), 1u);
  EXPECT_FALSE(w.to_json().contains("notes"));
}

TEST(Health, TripThatBeganMidRunAndLastedToTheExitCounts) {
  // The controller fell silent 6.5 s before the plant's end: the watchdog stayed tripped to
  // the amplifier's exit. That is a fault, not the end of the commands.
  const HealthThresholds t;
  Verdict v;
  v.add_summary("amplifier_output-0", amp_summary(0, 1000, 1, 1, 0, 6.5), t);
  EXPECT_FALSE(v.pass());
  ASSERT_EQ(v.lines("rig").size(), 2u);
  EXPECT_NE(v.lines("rig")[1].find("watchdog trips = 1"), std::string::npos) << v.lines("rig")[1];
  // Just inside the window (the end's own trip), and a trip reported without its time.
  Verdict w;
  w.add_summary("amplifier_output-0", amp_summary(0, 1000, 1, 1, 0, 0.25), t);
  EXPECT_TRUE(w.pass());
  json old = amp_summary(0, 1000, 1, 1, 0);
  old.erase("watchdog_at_exit_before_end_s");
  Verdict x;
  x.add_summary("amplifier_output-0", old, t);
  EXPECT_FALSE(x.pass());
}

TEST(Health, RecorderLossesAreJudgedPerTopic) {
  // 1 % pooled, but the 1 Hz heartbeat lost 5 of its 12: the low-rate topic fails alone.
  const HealthThresholds t;
  Verdict v;
  v.add_recorder_losses({{"hasel/eng/measurement", 0, 11500}, {"hasel/sys/heartbeat", 5, 7}}, {},
                        t);
  EXPECT_FALSE(v.pass());
  const auto lines = v.lines("rig");
  ASSERT_EQ(lines.size(), 2u);
  EXPECT_NE(lines[1].find("hasel/sys/heartbeat (5 of 12)"), std::string::npos) << lines[1];
  // A topic the run writes with no row at all fails; one recorded in full passes.
  Verdict w;
  w.add_recorder_losses({{"hasel/eng/measurement", 0, 11500}},
                        {"hasel/eng/measurement", "hasel/eng/reference"}, t);
  EXPECT_FALSE(w.pass());
  EXPECT_NE(w.lines("rig")[1].find("hasel/eng/reference (no row recorded)"), std::string::npos)
      << w.lines("rig")[1];
  Verdict x;
  x.add_recorder_losses({{"hasel/eng/measurement", 0, 11500}, {"hasel/eng/reference", 0, 11500}},
                        {"hasel/eng/measurement", "hasel/eng/reference"}, t);
  EXPECT_TRUE(x.pass());
  EXPECT_EQ(x.checks().size(), 2u);
}

// A secured service's summary carries what DDS Security refused (its "security" block): a
// refused participant, or a refused remote writer, fails the verdict at the default 0 and
// names the counts; an open service's summary (no block) has no such check.
TEST(Health, WhatDdsSecurityRefusedFailsTheVerdict) {
  const json refused = {{"refused_participants", 2}, {"unauthenticated", 1},
                        {"not_authenticated", 1},    {"handshake_failures", 3},
                        {"refused_endpoints", 0},    {"refused", json::array()}};
  json j = amp_summary(0, 1000, 0, 0, 0);
  {
    Verdict open;
    open.add_summary("amplifier_output-0", j, {});
    EXPECT_TRUE(open.pass());
    EXPECT_EQ(open.checks().size(), 3u);  // misses, trips, stale: no security check
  }
  j["security"] = refused;
  Verdict v;
  v.add_summary("amplifier_output-0", j, {});
  EXPECT_FALSE(v.pass());
  bool named = false;
  for (const auto& c : v.checks()) {
    if (c.what.find("DDS Security refused participants (unauthenticated 1, not authenticated "
                    "1") != std::string::npos) {
      named = true;
      EXPECT_EQ(c.value, 2);
      EXPECT_FALSE(c.ok());
    }
    if (c.what.find("refused remote writers/readers") != std::string::npos) {
      EXPECT_TRUE(c.ok()) << c.what;
    }
  }
  EXPECT_TRUE(named);
  HealthThresholds lenient;
  lenient.max_security_refusals = 2;
  Verdict w;
  w.add_summary("amplifier_output-0", j, lenient);
  EXPECT_TRUE(w.pass());
  j["security"]["refused_participants"] = 0;
  j["security"]["refused_endpoints"] = 1;
  Verdict e;
  e.add_summary("amplifier_output-0", j, {});
  EXPECT_FALSE(e.pass());
}

TEST(Health, AVerdictThatCheckedNothingFails) {
  Verdict v;
  EXPECT_FALSE(v.pass());
  EXPECT_FALSE(v.to_json()["pass"].get<bool>());
  EXPECT_NE(v.lines("rig").back().find("nothing was checked"), std::string::npos);
}

TEST(Health, LockstepStatisticsHaveNoDeadline) {
  // A lockstep compute statistic records no deadline: never a miss fraction.
  const json s = {{"mode", "lockstep"}, {"compute", {{"count", 10}, {"deadline_misses", 10}}}};
  Verdict v;
  v.add_summary("controller-0", s, HealthThresholds{});
  EXPECT_TRUE(v.checks().empty());
  v.add_tracking_rms(31e-6, HealthThresholds{});
  EXPECT_TRUE(v.pass());
}

TEST(Health, ThresholdsAreThoseOfTheFile) {
  HealthThresholds t;
  t.max_watchdog_trips = 5;
  t.max_deadline_miss_fraction = 0.05;
  Verdict v;
  v.add_summary("amplifier_output-0", amp_summary(40, 1000, 5, 0, 0), t);
  EXPECT_TRUE(v.pass());
}

TEST(Health, MissingSummaryFails) {
  Verdict v;
  v.add_summary("controller-0", nullptr, HealthThresholds{});
  EXPECT_FALSE(v.pass());
  EXPECT_NE(v.lines("rig").back().find("controller-0 summary: not found"), std::string::npos);
}

TEST(Health, ServiceConfigErrorNamesFileAndKey) {
  const std::string path = (std::filesystem::temp_directory_path() /
                            ("hasel_health_" + std::to_string(getpid()) + ".json"))
                               .string();
  std::ofstream(path) << R"({"mode": "lockstep", "health": {"max_watchdog_trips": -2}})";
  hasel::service::Options o;
  o.config_path = path;
  try {
    (void)hasel::service::load_common(o, "controller");
    FAIL() << "accepted";
  } catch (const hasel::service::ConfigError& e) {
    EXPECT_EQ(e.key(), "health.max_watchdog_trips");
    EXPECT_EQ(e.file(), path);
  }
  std::ofstream(path) << R"({"mode": "lockstep", "health": {"max_watchdog_trips": 7}})";
  EXPECT_EQ(hasel::service::load_common(o, "controller").health.max_watchdog_trips, 7u);
  std::filesystem::remove(path);
}

}  // namespace
