#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>

#include "hasel/control/config_files.hpp"
#include "test_support.hpp"

using namespace hasel::control;
using nlohmann::json;

namespace {
std::string error_of(const json& j) {
  try {
    parse_controller(j, "ctl.json");
  } catch (const ConfigFileError& e) {
    return e.what();
  }
  return "";
}
json good() {
  return json::parse(R"({"schema":"hasel-controller/1","nominal_load_mass_kg":0.2,
    "gains":{"kp_N_per_m":1000,"alpha1_A_per_N":0.4,"alpha2_C_per_m":10,"kQ_per_F":1.7e9,
             "Ki_ohm_per_F":3.2e8},
    "integral_action":{"enabled":true,"form":"corrected"}})");
}
}  // namespace

TEST(ControllerFile, ShippedFilesLoad) {
  for (const auto& e : std::filesystem::directory_iterator(test::deploy("controllers"))) {
    const auto c = load_controller_file(e.path().string());
    EXPECT_GT(c.controller.gains.kQ_per_F, 0) << e.path();
  }
  for (const auto& e : std::filesystem::directory_iterator(test::deploy("scenarios"))) {
    const auto s = load_scenario_file(e.path().string());
    EXPECT_GT(s.config.reference.duration_s(), 0) << e.path();
  }
}

TEST(ControllerFile, ErrorsNameFileAndKey) {
  EXPECT_EQ(error_of(good()), "");
  auto j = good();
  j["gains"].erase("kQ_per_F");
  EXPECT_NE(error_of(j).find("ctl.json: gains.kQ_per_F: missing"), std::string::npos)
      << error_of(j);
  j = good();
  j["gains"]["kp_N_per_m"] = -1;
  EXPECT_NE(error_of(j).find("gains.kp_N_per_m: out of range"), std::string::npos);
  j = good();
  j["gains"]["kp"] = 4;  // the paper's unitless name: not accepted
  EXPECT_NE(error_of(j).find("gains.kp: unknown key"), std::string::npos);
  j = good();
  j["integral_action"]["form"] = "sideways";
  EXPECT_NE(error_of(j).find("integral_action.form"), std::string::npos);
  j = good();
  j["gains"]["Ki_ohm_per_F"] = 0;
  EXPECT_NE(error_of(j).find("gains.Ki_ohm_per_F: must be > 0"), std::string::npos);
  j = good();
  j["nominal_load_mass_kg"] = "heavy";
  EXPECT_NE(error_of(j).find("nominal_load_mass_kg: must be a number"), std::string::npos);
}

TEST(ControllerFile, SaveLoadRoundTrip) {
  auto c = parse_controller(good(), "mem");
  c.controller.feedforward = true;
  c.controller.feedforward_lead_s = 0.002;
  c.estimator.charge = ChargeMode::kCurrentIntegration;
  const auto path = (std::filesystem::temp_directory_path() / "hasel_ctl_roundtrip.json").string();
  save_controller_file(c, path);
  const auto d = load_controller_file(path);
  std::remove(path.c_str());
  EXPECT_EQ(d.controller.gains.Ki_ohm_per_F, c.controller.gains.Ki_ohm_per_F);
  EXPECT_TRUE(d.controller.feedforward);
  EXPECT_EQ(d.controller.feedforward_lead_s, 0.002);
  EXPECT_EQ(d.estimator.charge, ChargeMode::kCurrentIntegration);
}

TEST(ScenarioFile, ErrorsNameFileAndKey) {
  auto j = json::parse(R"({"schema":"hasel-scenario/1","reference":[{"type":"hold","duration_s":1}],
                          "plant":{"load_mass_kg":0.2,"stifness_scale":1.1}})");
  try {
    parse_scenario(j, "sc.json");
    FAIL();
  } catch (const ConfigFileError& e) {
    EXPECT_NE(std::string(e.what()).find("sc.json: plant.stifness_scale: unknown key"),
              std::string::npos)
        << e.what();
  }
}
