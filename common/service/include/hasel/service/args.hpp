// The command line of every service and the common part of its configuration (domain, tag,
// mode, period, timeouts, the actuators it serves and its instance name).
#pragma once

#include <cstddef>
#include <cstdint>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "hasel/deploy/health.hpp"
#include "hasel/deploy/realtime.hpp"
#include "hasel/service/config.hpp"

namespace hasel::service {

enum class Mode { kLockstep, kRealtime };
const char* to_string(Mode m);

struct Options {
  std::string config_path;
  std::optional<int> domain;
  std::optional<std::string> tag;
  std::optional<uint32_t> actuator;
  /// --actuator-count N: every service, in its own and its peers' view, serves 0..N-1 (the
  /// file's actuator keys are replaced by actuator_count N). Lets one deployment run the same
  /// service file with N actuators.
  std::optional<uint32_t> actuator_count;
  std::optional<Mode> mode;
  std::optional<std::string> partition;
  std::optional<uint64_t> seed;  ///< used by the plant simulator only
  /// --wait-for NAME (repeatable; the plant simulator only): a heartbeat that must be RUNNING
  /// before the clock starts, on top of the section's `wait_for` (a deployment's recorder, so
  /// its recording begins at sample 0).
  std::vector<std::string> wait_for;
};

/// Parses --config --domain --tag --actuator --actuator-count --mode --partition --seed
/// --wait-for --help.
/// Returns nullopt after printing help (exit 0) ; exits with status 2 on a usage error.
std::optional<Options> parse_args(int argc, char** argv, const std::string& service,
                                  const std::string& description);

/// A usage error of a component's arguments (hasel container): the message names the service.
class UsageError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};
/// The same for a component of a container: `args` without the program name; a usage error
/// throws UsageError instead of exiting the process.
std::optional<Options> parse_args(const std::vector<std::string>& args, const std::string& service,
                                  const std::string& description);

/// What every service takes from the file's top level (command-line values win).
struct Common {
  std::string kind;      ///< "controller", ...
  std::string instance;  ///< instance_name(kind, actuators): Heartbeat / CycleDone key
  int domain = 0;
  std::string tag;
  uint32_t actuator = 0;                 ///< actuators.front()
  std::vector<uint32_t> actuators;       ///< served by this process (one node each), ascending
  std::optional<uint32_t> cli_actuator;  ///< --actuator (then every service serves only it)
  Mode mode = Mode::kLockstep;
  std::string partition = "sim";
  double period_s = 1e-3;
  int64_t period_ns = 1000000;
  double startup_timeout_s = 20;  ///< discovery / peers
  double peer_timeout_s = 5;      ///< lockstep: a silent peer for this long ends the run
  /// `dispatch`: "listener": inputs are processed in the readers' data-available listeners
  /// (Shell::listen); "waitset": by the main thread woken by a WaitSet (the baseline bench_rig
  /// compares against); "auto" (default): listener in lockstep, waitset in real time.
  bool listener_dispatch = true;
  Config root;
  Config section;  ///< the service's own section (root[kind])
  /// The file's `health` section (hasel/deploy/health.hpp): the verdict of print_summary.
  deploy::HealthThresholds health;
  /// The real-time options in force (hasel/service/realtime.hpp; from the deployment).
  deploy::RealtimeOptions realtime;
};

Common load_common(const Options& o, const std::string& kind);

/// The actuators a service of `kind` serves: `--actuator` (one) wins; else `actuators`
/// ([ids]) or `actuator_count` (N -> 0..N-1) of its own section; else the same keys at the top
/// level; else `actuator_id` (default 0). Ids are unique, sorted, < ALL_ACTUATORS; at most
/// kMaxActuators. Every service computes its peers' sets with this from the shared file.
constexpr size_t kMaxActuators = 1024;
std::vector<uint32_t> actuators_of(const Config& root, const std::string& kind,
                                   std::optional<uint32_t> cli_actuator);

/// Instance names: "<kind>-<actuator>" for one actuator (unchanged from the single-actuator
/// rig), "<kind>-<first>..<last>" for a contiguous range, "<kind>-<a>+<b>+..." otherwise.
std::string instance_name(const std::string& kind, uint32_t actuator);
std::string instance_name(const std::string& kind, const std::vector<uint32_t>& actuators);

/// Index of `actuator` in a sorted set, or nullopt (a sample for someone else's actuator).
std::optional<size_t> index_of(const std::vector<uint32_t>& actuators, uint32_t actuator);

}  // namespace hasel::service
