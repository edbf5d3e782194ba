// Test helpers shared by the suites that drive the `hasel` command line as a child process:
// run it to its end (output into a file, killed after a timeout), or keep it running in the
// background; a fresh folder per test; a file's content and its lines. HASEL_CLI_EXE is the
// path of the hasel executable (a compile definition of each test target).
#pragma once

#include <gtest/gtest.h>
#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <memory>
#include <optional>
#include <sstream>
#include <string>
#include <vector>

#include "hasel/deploy/process.hpp"

namespace hasel_test {

inline std::string slurp(const std::string& path) { return hasel::deploy::read_file(path); }

inline std::vector<std::string> lines_of(const std::string& s) {
  std::vector<std::string> out;
  std::istringstream in(s);
  for (std::string l; std::getline(in, l);) out.push_back(l);
  return out;
}

/// A fresh folder per test, <tmp>/<prefix>_<pid>_<test name>; removed at the end unless the
/// test failed (then it is kept for a look at the logs).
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
    if (!::testing::Test::HasFailure()) std::filesystem::remove_all(path, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
};

struct CliRun {
  int status = -1;  ///< -1: timed out (then stopped)
  std::string output;
  double seconds = 0;
};

/// Runs hasel with `args`, stdout + stderr into `log`; stopped (SIGINT, then SIGKILL after 10 s)
/// if still running after timeout_s.
inline CliRun run_hasel(const std::vector<std::string>& args, const std::string& log,
                        double timeout_s) {
  const auto t0 = std::chrono::steady_clock::now();
  hasel::deploy::ChildProcess c(HASEL_CLI_EXE, args, log);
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

/// `hasel <args>` in the background, output into `log`; stopped if still running at destruction.
class BackgroundCli {
 public:
  BackgroundCli(const std::vector<std::string>& args, const std::string& log)
      : child_(std::make_unique<hasel::deploy::ChildProcess>(HASEL_CLI_EXE, args, log)) {}
  /// The exit status, or -1 if still running after timeout_s (then it is stopped).
  int wait(double timeout_s) {
    if (auto st = child_->wait(timeout_s)) return *st;
    child_->stop(SIGTERM, 3);
    return -1;
  }
  bool running() { return child_->running(); }
  pid_t pid() const { return child_->pid(); }
  std::string output() const { return slurp(child_->log_file()); }

 private:
  std::unique_ptr<hasel::deploy::ChildProcess> child_;
};

}  // namespace hasel_test
