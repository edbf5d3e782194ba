#include "hasel/io/experiment_csv.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <cmath>
#include <fstream>

namespace hasel::io {
namespace {

std::string write_temp(const std::string& name, const std::string& text) {
  // Unique per process: ctest runs cases in parallel processes.
  const std::string path = ::testing::TempDir() + std::to_string(getpid()) + "_" + name;
  std::ofstream(path) << text;
  return path;
}

std::string read_error(const std::string& path) {
  try {
    read_experiment(path);
  } catch (const CsvError& e) {
    return e.what();
  }
  return "";
}

TEST(ExperimentCsv, RoundTripPutsRequiredColumnsFirstAndKeepsMeta) {
  Experiment e;
  e.set_column("q_ref_m", {1, 2});
  e.set_column("i_A", {1e-6, 2e-6});
  e.set_column("t_s", {0, 0.001});
  e.set_column("q_m", {0.001, 0.002});
  e.set_column("v_V", {100, 200});
  e.meta = {{"load_mass_kg", 0.2}, {"description", "test"}};
  const std::string path = ::testing::TempDir() + std::to_string(getpid()) + "_roundtrip.csv";
  write_experiment(e, path);
  std::ifstream in(path);
  std::string header;
  std::getline(in, header);
  EXPECT_EQ(header, "t_s,v_V,q_m,i_A,q_ref_m");
  const auto back = read_experiment(path);
  EXPECT_EQ(back.rows(), 2u);
  EXPECT_DOUBLE_EQ(back.column("q_m")[1], 0.002);
  EXPECT_DOUBLE_EQ(back.column("q_ref_m")[0], 1.0);
  EXPECT_EQ(back.meta["load_mass_kg"], 0.2);
}

TEST(ExperimentCsv, ReadsColumnsInAnyOrder) {
  const auto path = write_temp("order.csv", "t_s,v_cmd_V,v_V,q_m,i_A\n0,1,2,3,4\n0.5,1,2,3,4\n");
  const auto e = read_experiment(path);
  EXPECT_DOUBLE_EQ(e.column("v_V")[0], 2.0);
  EXPECT_DOUBLE_EQ(e.column("i_A")[1], 4.0);
}

TEST(ExperimentCsv, BadInputNamesFileAndLine) {
  auto p1 = write_temp("bad1.csv", "t_s,v_V,q_m,i_A\n0,1,2,3\n0,1,x,3\n");
  EXPECT_NE(read_error(p1).find(p1 + ":3: column 'q_m': not a number"), std::string::npos)
      << read_error(p1);
  auto p2 = write_temp("bad2.csv", "t_s,v_V,q_m,i_A\n0,1,2,3\n0,1,2\n");
  EXPECT_NE(read_error(p2).find(p2 + ":3: expected 4 cells"), std::string::npos) << read_error(p2);
  auto p3 = write_temp("bad3.csv", "t_s,v_V,q_m\n0,1,2\n");
  EXPECT_NE(read_error(p3).find("missing required column 'i_A'"), std::string::npos);
  auto p4 = write_temp("bad4.csv", "t_s,v_V,q_m,i_A\n0,1,2,3,9\n");
  EXPECT_NE(read_error(p4).find(p4 + ":2: more than 4 cells"), std::string::npos) << read_error(p4);
  auto p5 = write_temp("bad5.csv", "");
  EXPECT_NE(read_error(p5).find("empty file"), std::string::npos);
  EXPECT_NE(read_error("/nonexistent.csv").find("cannot open"), std::string::npos);
}

TEST(ExperimentCsv, NonFiniteCellsAreKeptForTheConsumerToJudge) {
  auto p = write_temp("nan.csv", "t_s,v_V,q_m,i_A\n0,1,nan,3\n");
  const auto e = read_experiment(p);
  EXPECT_TRUE(std::isnan(e.column("q_m")[0]));
}

TEST(ExperimentCsv, ReadsTheSharedRealDataWhenPresent) {
  const std::string path = std::string(HASEL_SHARED_DIR) + "/data/eth-peano-hasel-60g/sine_7Hz.csv";
  if (!std::ifstream(path)) GTEST_SKIP() << "shared data absent: " << path;
  const auto e = read_experiment(path);
  EXPECT_EQ(e.rows(), 120001u);
  EXPECT_TRUE(e.has("laser_raw_V"));
}

}  // namespace
}  // namespace hasel::io
