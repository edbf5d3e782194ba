// Test helpers: run `hasel ...` as a child (output into a file) and read files.
#pragma once

#include <gtest/gtest.h>
#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "hasel/deploy/process.hpp"

namespace deploy_test {

inline std::string slurp(const std::string& path) { return hasel::deploy::read_file(path); }

/// A fresh folder per test, <tmp>/<prefix>_<pid>_<test name>, removed at the end.
struct TempDir {
  std::filesystem::path path;
  explicit TempDir(const std::string& prefix) {
    path = std::filesystem::temp_directory_path() /
           (prefix + "_" + std::to_string(getpid()) + "_" +
            ::testing::UnitTest::GetInstance()->current_test_info()->name());
    std::filesystem::remove_all(path);
    std::filesystem::create_directories(path);
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path, ec);
  }
};

struct CliRun {
  int status = -1;  ///< -1: timed out (then killed)
  std::string output;
  double seconds = 0;
};

/// Runs hasel with `args`, stdout + stderr into `log`, killed after timeout_s.
inline CliRun run_hasel(const std::vector<std::string>& args, const std::string& log,
                        double timeout_s) {
  hasel::deploy::ProcessSpec spec;
  spec.name = "hasel";
  spec.exe = HASEL_CLI_EXE;
  spec.args = args;
  spec.log_file = log;
  const auto t0 = std::chrono::steady_clock::now();
  hasel::deploy::ChildProcess c(spec);
  CliRun r;
  if (auto st = c.wait(timeout_s)) {
    r.status = *st;
  } else {
    c.stop(SIGINT, 10);
  }
  r.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  r.output = slurp(log);
  return r;
}

inline std::vector<std::string> lines_of(const std::string& s) {
  std::vector<std::string> out;
  std::istringstream in(s);
  for (std::string l; std::getline(in, l);) out.push_back(l);
  return out;
}

}  // namespace deploy_test
