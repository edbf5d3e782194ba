// Child processes of the launchers (`hasel launch`, `hasel rig`), and of the multi-process tests
// and rig benchmarks: fork + exec with a working directory and extra environment, output into a
// log file or a pipe, exit status as a number (128 + signal when killed), stop = a first signal,
// a grace period, then SIGKILL. Children die with the launcher (PR_SET_PDEATHSIG) and live in
// their own process group, so a terminal's Ctrl-C reaches the launcher only and the launcher
// decides how they stop.
#pragma once

#include <sys/types.h>

#include <algorithm>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "hasel/deploy/data_dir.hpp"  // services_dir_beside_self()

namespace hasel::deploy {

struct ProcessSpec {
  std::string name;
  std::string exe;                         ///< path of the executable
  std::vector<std::string> args;           ///< argv[1..]
  std::string cwd;                         ///< "" = the launcher's
  std::map<std::string, std::string> env;  ///< set on top of the launcher's environment
  std::string log_file;  ///< stdout + stderr into this file (truncated) unless `capture`
  bool capture = false;  ///< stdout + stderr into a pipe: output_fd()
  /// stop() and the destructor: SIGTERM, then SIGKILL after this many seconds.
  double stop_grace_s = 3;
};

class ChildProcess {
 public:
  /// Starts the process. Throws std::runtime_error if fork/pipe fail; a failed exec shows as
  /// status 127 with the reason in the output.
  explicit ChildProcess(const ProcessSpec& spec);
  /// The common case: `exe args...` with stdout + stderr into log_file (truncated), named after
  /// the executable's file name, the launcher's working directory and environment.
  ChildProcess(const std::string& exe, const std::vector<std::string>& args,
               const std::string& log_file, double stop_grace_s = 3);
  ~ChildProcess();  ///< stop() if still running
  ChildProcess(const ChildProcess&) = delete;
  ChildProcess& operator=(const ChildProcess&) = delete;

  const std::string& name() const { return name_; }
  const std::string& log_file() const { return log_; }
  pid_t pid() const { return pid_; }
  /// Read end of the output pipe (non-blocking), -1 without `capture` or after close_output().
  int output_fd() const { return out_fd_; }
  void close_output();

  /// Exit status once exited, without blocking.
  std::optional<int> poll();
  /// Exit status, waiting up to timeout_s for it.
  std::optional<int> wait(double timeout_s);
  std::optional<int> status() const { return status_; }
  bool running() { return !poll().has_value(); }
  void signal(int sig);
  /// `first` now, SIGKILL after grace_s; the exit status (waits for it).
  int stop(int first, double grace_s);
  /// stop(SIGTERM, the spec's stop_grace_s).
  int stop();

 private:
  std::string name_, log_;
  double stop_grace_s_ = 3;
  pid_t pid_ = -1;
  int out_fd_ = -1;
  std::optional<int> status_;
};

/// The executable of `program`: <bin_dir>/<program>/<program> (the build tree's layout),
/// <bin_dir>/<program>, then (search_path) the PATH. "" if none is executable.
std::string find_executable(const std::string& program, const std::string& bin_dir,
                            bool search_path = true);

/// "status 3", "killed by signal 9 (SIGKILL)": an exit status in words.
std::string describe_status(int status);
/// "<name> exited with status 3", "<name> was killed by signal 9 (SIGKILL)".
std::string describe_exit(const std::string& name, int status);

/// Reads captured outputs and writes each complete line as "[name] line" to stdout, and the
/// raw line to an optional log file. Partial lines are completed at end of file.
class OutputPump {
 public:
  OutputPump();
  ~OutputPump();
  void add(ChildProcess& child, const std::string& log_file);
  /// Pads prefixes to names of this length (else: the longest added so far).
  void set_width(std::size_t w) { width_ = std::max(width_, w); }
  /// Waits up to timeout_ms for output, then forwards everything available.
  void pump(int timeout_ms);
  /// Forwards what is left of a child's output (after it exited) and closes it.
  void drain(ChildProcess& child);
  /// A line of the launcher itself, "[launch] ..." (same stream, so the order holds).
  void say(const std::string& line);

 private:
  struct Stream;
  void read_from(Stream& s, bool to_eof);
  std::vector<std::unique_ptr<Stream>> streams_;
  std::size_t width_ = 0;
};

/// SIGINT / SIGTERM caught while alive (previous handlers restored after). received() is the
/// first signal number (0 = none), count() how many arrived (a second Ctrl-C hurries the stop).
class StopSignals {
 public:
  StopSignals();
  ~StopSignals();
  StopSignals(const StopSignals&) = delete;
  StopSignals& operator=(const StopSignals&) = delete;
  int received() const;
  int count() const;
};

/// The whole content of a file ("" if it cannot be read): a child's log.
std::string read_file(const std::string& path);

/// CPU time (user + system, s) process `pid` has used so far, from /proc/<pid>/stat; nullopt
/// once it is gone.
std::optional<double> process_cpu_s(pid_t pid);

/// The JSON of the last "<instance> summary {...}" line in a child's log (what every service
/// prints at exit, service::print_summary) whose JSON parses, or null when there is none. With
/// `kind`, only an instance of that service kind ("plant_simulator": plant_simulator,
/// plant_simulator-3) at the start of its line: the components of a container share one log
/// (each writes its lines whole: service::LogLine).
nlohmann::json summary_in_log(const std::string& path, const std::string& kind = "");

}  // namespace hasel::deploy
