// The actuator set of a service (actuators / actuator_count / actuator_id / --actuator), the
// process instance names built from it, and the routing index used by every service main.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>

#include "hasel/service/runtime.hpp"

using hasel::service::actuators_of;
using hasel::service::Config;
using hasel::service::ConfigError;
using hasel::service::index_of;
using hasel::service::instance_name;
using nlohmann::json;

namespace {
Config cfg(const json& j) { return Config(j, "rig.json", "", "."); }
using Ids = std::vector<uint32_t>;
}  // namespace

TEST(Actuators, SingleActuatorConfigsAreUnchanged) {
  EXPECT_EQ(actuators_of(cfg(json::object()), "controller", std::nullopt), Ids{0});
  EXPECT_EQ(actuators_of(cfg({{"actuator_id", 3}}), "controller", std::nullopt), Ids{3});
  EXPECT_EQ(instance_name("controller", Ids{3}), "controller-3");
  EXPECT_EQ(instance_name("controller", Ids{3}), instance_name("controller", 3u));
}

TEST(Actuators, TopLevelListOrCount) {
  EXPECT_EQ(actuators_of(cfg({{"actuator_count", 4}}), "controller", std::nullopt),
            (Ids{0, 1, 2, 3}));
  EXPECT_EQ(actuators_of(cfg({{"actuators", {7, 2, 5}}}), "controller", std::nullopt),
            (Ids{2, 5, 7}));
}

TEST(Actuators, SectionOverridesTopLevelAndCommandLineOverridesBoth) {
  const json j = {{"actuator_count", 4}, {"controller", {{"actuators", {1, 2}}}}};
  EXPECT_EQ(actuators_of(cfg(j), "controller", std::nullopt), (Ids{1, 2}));
  EXPECT_EQ(actuators_of(cfg(j), "amplifier_output", std::nullopt), (Ids{0, 1, 2, 3}));
  EXPECT_EQ(actuators_of(cfg(j), "controller", 9u), Ids{9});
  const json k = {{"actuator_id", 0}, {"plant_simulator", {{"actuator_count", 2}}}};
  EXPECT_EQ(actuators_of(cfg(k), "plant_simulator", std::nullopt), (Ids{0, 1}));
  EXPECT_EQ(actuators_of(cfg(k), "controller", std::nullopt), Ids{0});
}

TEST(Actuators, BadSetsNameTheKey) {
  const auto msg = [](const json& j) {
    try {
      actuators_of(cfg(j), "controller", std::nullopt);
    } catch (const ConfigError& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  EXPECT_EQ(msg({{"actuators", {1, 1}}}), "rig.json: actuators: duplicate actuator id");
  EXPECT_NE(
      msg({{"actuators", json::array()}}).find("rig.json: actuators: expected a non-empty array"),
      std::string::npos);
  EXPECT_NE(
      msg({{"actuators", json::array({-1})}}).find("rig.json: actuators: expected actuator ids"),
      std::string::npos);
  EXPECT_NE(msg({{"actuators", json::array({4294967295LL})}}).find("expected actuator ids"),
            std::string::npos);  // ALL_ACTUATORS
  EXPECT_NE(msg({{"actuator_count", 0}}).find("rig.json: actuator_count: value 0 outside"),
            std::string::npos);
  EXPECT_NE(msg({{"actuator_count", 2}, {"actuators", json::array({0})}})
                .find("either actuators or actuator_count"),
            std::string::npos);
  EXPECT_NE(
      msg({{"actuator_count", 2}, {"actuator_id", 0}}).find("rig.json: actuator_id: give either"),
      std::string::npos);
  EXPECT_NE(msg({{"controller", {{"actuators", {0, 0}}}}})
                .find("rig.json: controller.actuators: duplicate"),
            std::string::npos);
}

TEST(Actuators, ActuatorCountOnTheCommandLineReplacesTheFileKeys) {
  // A file with actuator keys at the top and in sections; --actuator-count 4 gives every
  // service, in its own and its peers' view, actuators 0..3 (what the sim-fleet deployment does).
  const std::string path = "/tmp/hasel_actuator_count_" + std::to_string(getpid()) + ".json";
  std::ofstream(path) << json{{"actuator_id", 2},
                              {"controller", {{"actuators", {5, 6}}}},
                              {"plant_simulator", {{"actuator_count", 2}, {"duration_s", 1.0}}}}
                             .dump();
  std::vector<std::string> args{"controller", "--config", path, "--actuator-count", "4"};
  std::vector<char*> argv;
  for (auto& a : args) argv.push_back(a.data());
  const auto o =
      hasel::service::parse_args(static_cast<int>(argv.size()), argv.data(), "controller", "test");
  ASSERT_TRUE(o && o->actuator_count);
  const auto c = hasel::service::load_common(*o, "controller");
  EXPECT_EQ(c.actuators, (Ids{0, 1, 2, 3}));
  EXPECT_EQ(c.instance, "controller-0..3");
  for (const char* peer : {"plant_simulator", "sensor_acquisition", "amplifier_output"})
    EXPECT_EQ(actuators_of(c.root, peer, c.cli_actuator), (Ids{0, 1, 2, 3})) << peer;
  EXPECT_DOUBLE_EQ(c.root.section("plant_simulator").number("duration_s"),
                   1.0);  // the rest is kept
  std::remove(path.c_str());
}

TEST(Actuators, InstanceNamesOfProcesses) {
  EXPECT_EQ(instance_name("controller", Ids{0, 1, 2, 3}), "controller-0..3");
  EXPECT_EQ(instance_name("controller", Ids{4, 5}), "controller-4..5");
  EXPECT_EQ(instance_name("controller", Ids{0, 2, 5}), "controller-0+2+5");
  // Longer than the IDL bound (63): first, last, count and a hash; distinct sets differ.
  Ids many, other;
  for (uint32_t i = 0; i < 40; ++i) many.push_back(2 * i);
  other = many;
  other[5] = 11;
  std::sort(other.begin(), other.end());
  const std::string n = instance_name("sensor_acquisition", many);
  EXPECT_LE(n.size(), 63u);
  EXPECT_EQ(n.rfind("sensor_acquisition-0~78n40h", 0), 0u) << n;
  EXPECT_NE(n, instance_name("sensor_acquisition", other));
}

TEST(Actuators, RoutingIndex) {
  const Ids ids{2, 5, 7};
  EXPECT_EQ(index_of(ids, 2), 0u);
  EXPECT_EQ(index_of(ids, 7), 2u);
  EXPECT_FALSE(index_of(ids, 3).has_value());  // someone else's actuator: dropped
  EXPECT_FALSE(index_of(ids, 0xFFFFFFFFu).has_value());
  EXPECT_FALSE(index_of(Ids{}, 0).has_value());
}
