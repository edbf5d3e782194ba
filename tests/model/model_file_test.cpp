// Model files: the shipped default matches the built-in one, round trips, and every bad case
// gives a message naming the file and the key.
#include "hasel/model/model_file.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <fstream>
#include <limits>

#include "hasel/model/geometry.hpp"

namespace hasel::model {
namespace {

const std::string kDefault = std::string(HASEL_SOURCE_DIR) + "/deploy/models/default_rig.json";

std::string write_temp(const std::string& text) {
  // ctest runs each case as its own process, in parallel: names must differ across processes.
  static int n = 0;
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  std::string name = std::string(info->test_suite_name()) + "_" + info->name();
  for (char& c : name)
    if (c == '/') c = '_';
  const std::string path = ::testing::TempDir() + "hasel_model_" + name + "_" +
                           std::to_string(getpid()) + "_" + std::to_string(n++) + ".json";
  std::ofstream(path) << text;
  return path;
}

std::string mutate(const std::function<void(nlohmann::json&)>& f) {
  std::ifstream in(kDefault);
  nlohmann::json j = nlohmann::json::parse(in);
  f(j);
  return write_temp(j.dump(2));
}

std::string load_error(const std::string& path) {
  try {
    load_model_file(path);
  } catch (const ModelFileError& e) {
    return e.what();
  }
  return "";
}

TEST(ModelFile, ShippedDefaultEqualsBuiltIn) {
  const auto m = load_model_file(kDefault);
  const auto d = default_rig_params();
  EXPECT_DOUBLE_EQ(m.params.A_m2, d.A_m2);
  EXPECT_DOUBLE_EQ(m.params.v.phi1_m_per_kg, d.v.phi1_m_per_kg);
  EXPECT_DOUBLE_EQ(m.params.h.lambda1_Ns_per_m2, d.h.lambda1_Ns_per_m2);
  EXPECT_DOUBLE_EQ(m.params.n_pouches, d.n_pouches);
}

TEST(ModelFile, RoundTrips) {
  ModelFile m = load_model_file(kDefault);
  const std::string path =
      ::testing::TempDir() + "hasel_roundtrip_" + std::to_string(getpid()) + ".json";
  save_model_file(m, path);
  const auto back = load_model_file(path);
  EXPECT_EQ(to_json(back), to_json(m));
}

struct BadCase {
  const char* name;
  std::function<void(nlohmann::json&)> mutate;
  const char* key;
  const char* what;
};

class BadModelFile : public ::testing::TestWithParam<BadCase> {};

TEST_P(BadModelFile, NamesFileAndKey) {
  const auto& c = GetParam();
  const std::string path = mutate(c.mutate);
  const std::string msg = load_error(path);
  ASSERT_FALSE(msg.empty()) << c.name << " was accepted";
  EXPECT_NE(msg.find(path), std::string::npos) << msg;
  EXPECT_NE(msg.find(c.key), std::string::npos) << msg;
  EXPECT_NE(msg.find(c.what), std::string::npos) << msg;
}

INSTANTIATE_TEST_SUITE_P(
    Cases, BadModelFile,
    ::testing::Values(
        BadCase{"missing", [](auto& j) { j["springs"]["v"].erase("theta0_N_per_m"); },
                "springs.v.theta0_N_per_m", "missing"},
        BadCase{"missing_section", [](auto& j) { j.erase("geometry"); }, "geometry", "missing"},
        BadCase{"wrong_type", [](auto& j) { j["geometry"]["w_m"] = "wide"; }, "geometry.w_m",
                "expected a number"},
        BadCase{"negative_length", [](auto& j) { j["geometry"]["L_p_m"] = -0.01; },
                "geometry.L_p_m", "positive"},
        BadCase{"zero_resistance", [](auto& j) { j["electrical"]["r_ohm"] = 0; },
                "electrical.r_ohm", "positive"},
        BadCase{"impossible_diamond", [](auto& j) { j["geometry"]["A_m2"] = 1e-4; },
                "geometry.A_m2", "4A <= L_p^2"},
        BadCase{"electrode_too_long", [](auto& j) { j["geometry"]["L_e_m"] = 0.06; },
                "geometry.L_e_m", "L_e <= L_p"},
        BadCase{"unknown_key", [](auto& j) { j["geometry"]["foo"] = 1; }, "geometry.foo",
                "unknown key"},
        BadCase{"unknown_top_key", [](auto& j) { j["sprngs"] = nlohmann::json::object(); },
                "'sprngs'", "unknown key"},
        BadCase{"negative_stiffness", [](auto& j) { j["springs"]["v"]["theta0_N_per_m"] = -15; },
                "springs.v.theta0_N_per_m", "must be > 0 on the stroke range"},
        BadCase{"stiffness_negative_at_full_zip",
                [](auto& j) { j["springs"]["h"]["theta1_N_per_m2"] = -1e9; },
                "springs.h.theta0_N_per_m", "must be > 0 on the stroke range"},
        BadCase{"negative_damping", [](auto& j) { j["springs"]["h"]["lambda0_Ns_per_m"] = -2; },
                "springs.h.lambda0_Ns_per_m", "must be >= 0"},
        BadCase{"absurd_stack", [](auto& j) { j["geometry"]["n_pouches"] = 1e9; },
                "geometry.n_pouches", "at most 1000"},
        BadCase{"infinite_energy_at_rest", [](auto& j) { j["springs"]["h"]["phi0_m"] = 1e308; },
                "springs", "energy H at q = 0"}),
    [](const auto& info) { return std::string(info.param.name); });

// The damping must be passive where the springs go (the lengths of the stroke range), the same
// range identification keeps admissible: a b(l) that would be negative only at lengths the
// pouch never reaches loads; one negative at the shortest visited length does not.
TEST(ModelFile, DampingIsCheckedOnTheSpringLengthsTheStrokeVisits) {
  std::ifstream in(kDefault);
  nlohmann::json j = nlohmann::json::parse(in);
  const ModelParams p = parse_model(j, "default").params;
  const auto g0 = pouch_geometry(p, 0.0), g1 = pouch_geometry(p, full_zip_stroke(p));
  const double l_min = std::min(g0.l_h, g1.l_h);
  ASSERT_GT(l_min, 0.0);
  const double lambda1 = 100.0;
  j["springs"]["h"]["lambda1_Ns_per_m2"] = lambda1;
  j["springs"]["h"]["lambda0_Ns_per_m"] = -0.5 * lambda1 * l_min;  // b(0) < 0, b(l_min) > 0
  EXPECT_NO_THROW(parse_model(j, "visited.json"));
  j["springs"]["h"]["lambda0_Ns_per_m"] = -1.5 * lambda1 * l_min;  // b(l_min) < 0
  try {
    parse_model(j, "negative.json");
    FAIL() << "a damping negative on the visited lengths was accepted";
  } catch (const ModelFileError& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("springs.h.lambda0_Ns_per_m"), std::string::npos) << msg;
    EXPECT_NE(msg.find("spring lengths of the stroke range"), std::string::npos) << msg;
  }
}

TEST(ModelFile, NonFiniteNumberIsRejected) {
  std::ifstream in(kDefault);
  nlohmann::json j = nlohmann::json::parse(in);
  j["electrical"]["r_ohm"] = std::numeric_limits<double>::infinity();
  try {
    parse_model(j, "in-memory.json");
    FAIL() << "an infinite resistance was accepted";
  } catch (const ModelFileError& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("in-memory.json"), std::string::npos) << msg;
    EXPECT_NE(msg.find("electrical.r_ohm"), std::string::npos) << msg;
    EXPECT_NE(msg.find("finite"), std::string::npos) << msg;
  }
}

TEST(ModelFile, OverflowingLiteralNamesTheFile) {
  std::ifstream in(kDefault);
  std::string text((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const auto pos = text.find("\"r_ohm\": 8000.0");
  ASSERT_NE(pos, std::string::npos);
  text.replace(pos, 15, "\"r_ohm\": 1e999");
  const std::string path = write_temp(text);
  const std::string msg = load_error(path);
  EXPECT_NE(msg.find(path), std::string::npos) << msg;
  EXPECT_NE(msg.find("overflow"), std::string::npos) << msg;
}

TEST(ModelFile, SyntaxErrorNamesTheLine) {
  const std::string path = write_temp("{\n  \"geometry\": {\n    \"L_p_m\": 0.012,,\n  }\n}\n");
  const std::string msg = load_error(path);
  EXPECT_NE(msg.find(path + ":3:"), std::string::npos) << msg;
}

TEST(ModelFile, MissingFileIsNamed) {
  EXPECT_NE(load_error("/nonexistent/model.json").find("/nonexistent/model.json"),
            std::string::npos);
}

}  // namespace
}  // namespace hasel::model
