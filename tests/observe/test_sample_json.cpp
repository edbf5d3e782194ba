// observe::sample_json / find_topic: every IDL field as JSON, enums as labels, 64-bit exact.
#include <gtest/gtest.h>

#include "hasel/dds/strings.hpp"
#include "hasel/dds/topics.hpp"
#include "hasel/observe/sample_json.hpp"

using namespace hasel;

TEST(SampleJson, FindsTopicsByFullMiddleLeafAndTypeName) {
  const std::size_t m = *observe::find_topic("hasel/eng/measurement");
  EXPECT_EQ(dds::kAllTopics[m].name, dds::topic_names::kMeasurement);
  EXPECT_EQ(observe::find_topic("eng/measurement"), m);
  EXPECT_EQ(observe::find_topic("measurement"), m);
  EXPECT_EQ(observe::find_topic("Measurement"), m);
  EXPECT_EQ(dds::kAllTopics[*observe::find_topic("SimTruth")].name, dds::topic_names::kSimTruth);
  EXPECT_EQ(dds::kAllTopics[*observe::find_topic("truth")].name, dds::topic_names::kSimTruth);
  EXPECT_FALSE(observe::find_topic("measurements"));
  try {
    observe::require_topic("nope");
    FAIL() << "no throw";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("'nope'"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("hasel/sys/heartbeat"), std::string::npos);
  }
}

TEST(SampleJson, MeasurementFieldsExact) {
  msg::Measurement m{};
  m.seq = 7;
  m.sample_time_ns = 1'765'432'109'876'543'211;  // CLOCK_REALTIME-sized: beyond a double
  m.source_time_ns = 12;
  m.actuator_id = 3;
  m.q_m = 0.0012345678901234567;
  m.i_A = -2.5e-4;
  m.flags = 5;
  const auto j = observe::sample_json(*observe::find_topic("measurement"), &m);
  EXPECT_EQ(j["seq"].get<uint64_t>(), 7u);
  EXPECT_EQ(j["sample_time_ns"].get<int64_t>(), 1'765'432'109'876'543'211);
  EXPECT_EQ(j.dump().find("1765432109876543211") != std::string::npos, true);
  EXPECT_EQ(j["actuator_id"].get<uint32_t>(), 3u);
  EXPECT_EQ(j["q_m"].get<double>(), m.q_m);
  EXPECT_EQ(j["i_A"].get<double>(), m.i_A);
  EXPECT_EQ(j["flags"].get<uint32_t>(), 5u);
  EXPECT_EQ(j.size(), 11u);  // every IDL field of Measurement
}

TEST(SampleJson, EnumsAsLabelsStringsAsStrings) {
  msg::AmplifierStatus a{};
  a.state = hasel_AMPLIFIER_WATCHDOG;
  a.watchdog_trips = 2;
  dds::set_string(a.reason, "no command for 20 ms");
  const auto j = observe::sample_json(*observe::find_topic("amplifier_status"), &a);
  EXPECT_EQ(j["state"], "AMPLIFIER_WATCHDOG");
  EXPECT_EQ(j["reason"], "no command for 20 ms");
  EXPECT_EQ(j["watchdog_trips"], 2);
  msg::ControllerStatus c{};
  c.saturated = true;
  c.mode = hasel_CONTROLLER_CLOSED_LOOP;
  const auto k = observe::sample_json(*observe::find_topic("controller_status"), &c);
  EXPECT_EQ(k["saturated"], true);
  EXPECT_EQ(k["mode"], "CONTROLLER_CLOSED_LOOP");
}
