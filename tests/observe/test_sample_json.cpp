// observe::sample_json / find_topic: every IDL field as JSON, enums as labels, 64-bit exact.
#include <gtest/gtest.h>

#include "hasel/dds/strings.hpp"
#include "hasel/dds/topics.hpp"
#include "hasel/observe/observation.hpp"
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

// Every topic the rig publishes (dds::kPublishedTopics: the rig topics, then the Observation)
// is found by its full name, without "hasel/", by its last part and by its type, at its index.
TEST(SampleJson, EveryPublishedTopicIsFoundByEachOfItsNames) {
  ASSERT_EQ(dds::kPublishedTopics.size(), std::size(dds::kAllTopics) + 1);
  for (std::size_t i = 0; i < dds::kPublishedTopics.size(); ++i) {
    const std::string name(dds::kPublishedTopics[i].name);
    const std::string type(dds::kPublishedTopics[i].type_name);
    EXPECT_EQ(observe::find_topic(name), i) << name;
    EXPECT_EQ(observe::find_topic(name.substr(name.find('/') + 1)), i) << name;
    EXPECT_EQ(observe::find_topic(name.substr(name.rfind('/') + 1)), i) << name;
    EXPECT_EQ(observe::find_topic(type.substr(type.rfind(':') + 1)), i) << type;
    EXPECT_EQ(observe::topic_name(i), name);
    if (i < std::size(dds::kAllTopics)) {
      EXPECT_EQ(dds::kAllTopics[i].name, name);
    }
  }
  EXPECT_EQ(observe::find_topic(dds::topic_names::kObservation), observe::kObservationTopic);
}

// The recorder's Observation topic is named like any other, and its JSON carries the valid
// points and the latest samples of the present bits (each as its own topic's JSON).
TEST(SampleJson, ObservationTopicIsFoundAndItsSampleIsJson) {
  const std::size_t o = observe::kObservationTopic;
  for (const char* n : {"hasel/observe/actuator", "observe/actuator", "Observation", "observation"})
    EXPECT_EQ(observe::find_topic(n), o) << n;
  EXPECT_EQ(observe::topic_name(o), dds::topic_names::kObservation);
  EXPECT_EQ(observe::topic_type_name(o), "hasel::Observation");
  EXPECT_TRUE(observe::topic_per_actuator(o));
  EXPECT_FALSE(observe::topic_per_actuator(*observe::find_topic("clock_tick")));
  EXPECT_THROW(observe::topic_name(o + 1), std::out_of_range);
  try {
    observe::require_topic("nope");
    FAIL() << "no throw";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("hasel/observe/actuator"), std::string::npos);
  }
  msg::Observation ob{};
  ob.seq = 4;
  ob.sample_time_ns = 1'765'432'109'876'543'211;
  ob.actuator_id = 2;
  ob.decimation_s = 0.005;
  ob.n_points = 2;
  ob.points[0] = {10, 1e-3, 0.9e-3, 120.0, 118.5, 2e-6};
  ob.points[1] = {20, 2e-3, 1.9e-3, 240.0, 236.5, 4e-6};
  ob.points[2] = {30, 9, 9, 9, 9, 9};  // beyond n_points: not shown
  ob.present = hasel_OBS_MEASUREMENT | hasel_OBS_VOLTAGE_COMMAND;
  ob.measurement.seq = 99;
  ob.measurement.sample_time_ns = ob.sample_time_ns;
  ob.measurement.actuator_id = 2;
  ob.measurement.q_m = 1.9e-3;
  ob.voltage_command.v_cmd_V = 240.0;
  ob.reference.q_ref_m = 5;  // bit not set: not shown
  const auto j = observe::sample_json(o, &ob);
  EXPECT_EQ(j["seq"], 4u);
  EXPECT_EQ(j["sample_time_ns"].get<int64_t>(), 1'765'432'109'876'543'211);
  EXPECT_EQ(j["actuator_id"], 2u);
  ASSERT_EQ(j["points"].size(), 2u);
  EXPECT_EQ(j["points"][1]["sample_time_ns"], 20);
  EXPECT_EQ(j["points"][1]["v_cmd_V"].get<double>(), 240.0);
  EXPECT_EQ(j["points"][0]["i_A"].get<double>(), 2e-6);
  EXPECT_EQ(j["measurement"]["seq"], 99u);
  EXPECT_EQ(j["measurement"]["q_m"].get<double>(), 1.9e-3);
  EXPECT_EQ(j["voltage_command"]["v_cmd_V"].get<double>(), 240.0);
  EXPECT_FALSE(j.contains("reference"));
  EXPECT_FALSE(j.contains("controller_status"));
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
