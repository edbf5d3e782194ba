// hasel identify rejects bad options with the option named and a non-zero exit code, before
// any data is read.
#include <gtest/gtest.h>

#include <array>
#include <cstdio>
#include <string>

namespace {

struct Run {
  int rc = 0;
  std::string out;
};

Run run(const std::string& args) {
  const std::string cmd = std::string(HASEL_CLI_EXE) + " identify --model " + HASEL_SOURCE_DIR +
                          "/deploy/models/eth_peano_60g.json --data /nonexistent.csv --out "
                          "/tmp/hasel_identify_cli_never_written.json " +
                          args + " 2>&1";
  Run r;
  FILE* p = popen(cmd.c_str(), "r");
  if (!p) return {-1, "popen failed"};
  std::array<char, 512> buf{};
  while (fgets(buf.data(), buf.size(), p)) r.out += buf.data();
  r.rc = pclose(p);
  return r;
}

void expect_rejected(const std::string& args, const std::string& option) {
  const Run r = run(args);
  EXPECT_NE(r.rc, 0) << args << "\n" << r.out;
  EXPECT_NE(r.out.find(option), std::string::npos) << args << "\n" << r.out;
}

}  // namespace

TEST(IdentifyCli, BadNumbersAreRejectedNamingTheOption) {
  expect_rejected("--mass -1", "--mass");
  expect_rejected("--mass nan", "--mass");
  expect_rejected("--rate -5", "--rate");
  expect_rejected("--t-begin 2 --t-end 1", "--t-end");
  expect_rejected("--starts 0", "--starts");
  expect_rejected("--port maybe", "--port");
  expect_rejected("--max-rel-se 0", "--max-rel-se");
}

TEST(IdentifyCli, BadBoundsAreRejectedNamingTheBound) {
  expect_rejected("--no-admissible --bound v.theta0=nan:1", "--bound");
  expect_rejected("--no-admissible --bound v.theta0=2:1", "--bound");
  expect_rejected("--no-admissible --bound v.theta0=1x:", "--bound");
}
