// Shared runtime of the rig's services (see services/README.md): command line, configuration
// files with errors that name the file and the key, signals -> GuardCondition, heartbeat,
// peer waiting, the lockstep/realtime QoS choice and latency/deadline statistics.
//
// Nothing here knows about control or physics; the node classes (services/<name>/) do that
// without DDS, and each main.cpp glues a node to its ports with these helpers.
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <exception>
#include <functional>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "hasel/dds/dds.hpp"

namespace hasel::service {

// ------------------------------------------------------------------------------------------
// Configuration

/// "<file>: <key>: <problem>". Every service prints it and exits with status 2.
class ConfigError : public std::runtime_error {
 public:
  ConfigError(const std::string& file, const std::string& key, const std::string& problem)
      : std::runtime_error(file + ": " + key + ": " + problem), file_(file), key_(key) {}
  const std::string& file() const { return file_; }
  const std::string& key() const { return key_; }

 private:
  std::string file_, key_;
};

/// A view of one JSON object of a config file. Keys are plain member names; errors name the
/// full dotted key ("amplifier_output.watchdog_periods").
class Config {
 public:
  /// Reads and parses a file; throws ConfigError(file, "(file)", ...) on I/O or JSON errors.
  static Config load(const std::string& path);
  Config(nlohmann::json j, std::string file, std::string prefix, std::string base_dir);

  bool has(const std::string& key) const;
  /// A sub-object (an empty one when absent). Throws if present but not an object.
  Config section(const std::string& key) const;
  double number(const std::string& key, std::optional<double> def = std::nullopt,
                double min = -1e300, double max = 1e300) const;
  int64_t integer(const std::string& key, std::optional<int64_t> def = std::nullopt,
                  int64_t min = INT64_MIN, int64_t max = INT64_MAX) const;
  bool boolean(const std::string& key, std::optional<bool> def = std::nullopt) const;
  std::string string(const std::string& key, std::optional<std::string> def = std::nullopt) const;
  /// A file name, resolved relative to the config file's folder (absolute paths unchanged).
  std::string path(const std::string& key, std::optional<std::string> def = std::nullopt) const;
  std::vector<std::string> strings(const std::string& key,
                                   std::optional<std::vector<std::string>> def = std::nullopt) const;
  /// Throws on a key not in `allowed` (catches typos such as "watchdog_period").
  void allow_only(const std::vector<std::string>& allowed) const;

  const nlohmann::json& raw() const { return j_; }
  const std::string& file() const { return file_; }
  std::string key_name(const std::string& key) const { return prefix_.empty() ? key : prefix_ + "." + key; }
  [[noreturn]] void fail(const std::string& key, const std::string& problem) const {
    throw ConfigError(file_, key_name(key), problem);
  }

 private:
  const nlohmann::json* find(const std::string& key) const;
  nlohmann::json j_;
  std::string file_, prefix_, base_dir_;
};

// ------------------------------------------------------------------------------------------
// Command line and the common part of every service's configuration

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
};

/// Parses --config --domain --tag --actuator --actuator-count --mode --partition --seed --help. Returns
/// nullopt after printing help (exit 0) ; exits with status 2 on a usage error.
std::optional<Options> parse_args(int argc, char** argv, const std::string& service,
                                  const std::string& description);

/// What every service takes from the file's top level (command-line values win).
struct Common {
  std::string kind;      ///< "controller", ...
  std::string instance;  ///< instance_name(kind, actuators): Heartbeat / CycleDone key
  int domain = 0;
  std::string tag;
  uint32_t actuator = 0;            ///< actuators.front()
  std::vector<uint32_t> actuators;  ///< served by this process (one node each), ascending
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

// ------------------------------------------------------------------------------------------
// QoS: realtime uses the topic's profile (control_stream = best-effort keep-last 1); lockstep
// makes every data stream reliable keep-all (the lockstep profile), so no sample is dropped.

template <typename T>
dds::Qos stream_qos(Mode mode, const std::string& partition) {
  if (mode == Mode::kRealtime || dds::TopicTraits<T>::profile != dds::Profile::kControlStream) {
    return dds::topic_qos<T>(partition);
  }
  dds::Qos q = dds::qos_for(dds::Profile::kLockstep);
  if (!partition.empty() && dds::partitioned_by_deployment(dds::TopicTraits<T>::layer)) {
    q.partition(partition);
  }
  return q;
}

// ------------------------------------------------------------------------------------------
// Signals: SIGINT/SIGTERM -> stop, SIGUSR1 -> user flag (the amplifier's e-stop). Call
// Signals::install() FIRST in main (before any thread, Cyclone's included): it blocks the
// signals in every thread and handles them in one sigwait thread, which triggers the attached
// GuardConditions (never from a signal handler).

class Signals {
 public:
  static Signals& install();
  ~Signals();
  void attach(dds::GuardCondition* wake);  ///< triggered on every signal
  void detach();
  bool stop_requested() const { return stop_.load(); }
  bool take_usr1() { return usr1_.exchange(false); }
  int last_signal() const { return last_.load(); }
  void request_stop();

 private:
  Signals();
  void run();
  std::atomic<bool> stop_{false}, usr1_{false}, quit_{false};
  std::atomic<int> last_{0};
  std::mutex mu_;
  dds::GuardCondition* wake_ = nullptr;
  std::thread thread_;
};

// ------------------------------------------------------------------------------------------
// Clocks

int64_t realtime_ns();   ///< CLOCK_REALTIME (sample_time_ns in realtime runs)
int64_t monotonic_ns();  ///< CLOCK_MONOTONIC (periods, timeouts)

// ------------------------------------------------------------------------------------------
// Heartbeat: a thread publishing Heartbeat{service, state, pid, uptime} at `rate_Hz`, and at
// once on every state change.

class HeartbeatPublisher {
 public:
  HeartbeatPublisher(const dds::DomainParticipant& pp, std::string instance, double rate_Hz = 5);
  ~HeartbeatPublisher();
  void set_state(hasel_ServiceState s);
  hasel_ServiceState state() const { return state_.load(); }
  void stop();

 private:
  void publish();
  dds::Topic<msg::Heartbeat> topic_;
  dds::DataWriter<msg::Heartbeat> writer_;
  std::string instance_;
  std::atomic<hasel_ServiceState> state_{hasel_SERVICE_STARTING};
  std::atomic<bool> quit_{false};
  std::mutex mu_;
  uint64_t seq_ = 0;
  int64_t t0_;
  std::thread thread_;
  double rate_Hz_;
};

/// Reads everyone's heartbeats: which peers are RUNNING, and whether one has stopped.
class PeerMonitor {
 public:
  explicit PeerMonitor(const dds::DomainParticipant& pp);
  dds::DataReader<msg::Heartbeat>& reader() { return reader_; }
  /// Takes the new heartbeats and updates the table.
  void poll();
  bool running(const std::string& instance) const;
  /// STOPPING or FAILED, or its writer is gone (after having been seen).
  bool ended(const std::string& instance) const;
  std::vector<std::string> missing(const std::vector<std::string>& instances) const;

 private:
  struct Peer {
    hasel_ServiceState state = hasel_SERVICE_STARTING;
    bool gone = false;
  };
  dds::Topic<msg::Heartbeat> topic_;
  dds::DataReader<msg::Heartbeat> reader_;
  std::vector<std::pair<std::string, Peer>> peers_;
  Peer* find(const std::string& name);
  const Peer* find(const std::string& name) const;
};

/// Polls `ready()` every few ms until true, the stop signal, or the timeout (-> false).
bool wait_until(const std::function<bool()>& ready, double timeout_s, const Signals& sig);

template <typename T>
uint32_t ep_matched(const dds::DataReader<T>& r) { return r.matched_writers(); }
template <typename T>
uint32_t ep_matched(const dds::DataWriter<T>& w) { return w.matched_readers(); }

/// Throws std::runtime_error("<what>: no matched <topic> ... after N s") on timeout.
template <typename Endpoint>
void require_matched(const Endpoint& ep, const char* what, double timeout_s, const Signals& sig) {
  if (!wait_until([&] { return ep_matched(ep) > 0; }, timeout_s, sig) && !sig.stop_requested()) {
    throw std::runtime_error(std::string("no peer for ") + what + " (" + ep.topic_name() +
                             ") after " + std::to_string(timeout_s) + " s");
  }
}

// ------------------------------------------------------------------------------------------
// Statistics: latency samples (ns) and deadline misses.
//
// Percentiles come from a log-linear histogram (256 linear buckets per power of two, exact
// below 256 ns), so add() and p50()/p99() cost O(1) and O(buckets in use) whatever the run
// length: a service may publish them in its status every cycle. Resolution: a percentile is
// the midpoint of its bucket, within 0.2 % of the exact order statistic. max() is exact.

class LatencyStats {
 public:
  LatencyStats();
  /// Negative latencies count as 0. deadline_ns > 0: latency above it is a deadline miss.
  void add(int64_t latency_ns, int64_t deadline_ns = 0);
  void miss() { ++misses_; }
  uint64_t count() const { return n_; }
  uint64_t deadline_misses() const { return misses_; }
  int64_t percentile(double p) const;  ///< over every sample added
  int64_t p50() const { return percentile(0.5); }
  int64_t p99() const { return percentile(0.99); }
  int64_t max() const { return max_; }
  /// {"count":..,"deadline_misses":..,"p50_us":..,"p99_us":..,"max_us":..}
  nlohmann::json summary() const;

 private:
  static constexpr int kSubBits = 8;
  static size_t bucket_of(uint64_t v);
  static int64_t bucket_mid(size_t b);
  std::vector<uint64_t> hist_;
  size_t lo_ = SIZE_MAX, hi_ = 0;  ///< range of buckets in use
  uint64_t n_ = 0, misses_ = 0;
  int64_t max_ = 0;
};

/// Fixed-rate schedule on the monotonic clock: absolute deadlines t0 + k T; a tick that starts
/// more than one period late counts as a deadline miss; more than 20 periods behind, the
/// schedule is re-based (no burst of catch-up ticks).
class PeriodicSchedule {
 public:
  explicit PeriodicSchedule(int64_t period_ns) : period_(period_ns) {}
  void start(int64_t now_mono_ns) { next_ = now_mono_ns; }
  int64_t next_deadline() const { return next_; }
  /// Call when now >= next_deadline(): returns the lateness and advances.
  int64_t tick(int64_t now_mono_ns, LatencyStats* stats);

 private:
  int64_t period_;
  int64_t next_ = 0;
};

/// Prints one JSON line "<instance> summary {...}" to stderr (what the services report at exit).
void print_summary(const std::string& instance, const nlohmann::json& j);

/// Wraps a service main: catches ConfigError / other errors, prints them, returns the status
/// (0 ok, 2 bad config, 1 runtime error, 3 peer timeout).
class PeerTimeout : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};
int run_main(const std::string& service, const std::function<int()>& body);

// ------------------------------------------------------------------------------------------
// Shell: what every service main needs around its node: the loopback participant, a WaitSet
// with the stop GuardCondition and the Heartbeat reader attached, the heartbeat publisher,
// inactivity timeouts and "the plant simulator has ended" detection.

class Shell {
 public:
  Shell(const Common& c, Signals& sig);
  ~Shell();
  dds::DomainParticipant& participant() { return pp_; }
  HeartbeatPublisher& heartbeat() { return *hb_; }
  PeerMonitor& peers() { return *peers_; }
  const Common& common() const { return c_; }
  Signals& signals() { return sig_; }

  /// Attaches a ReadCondition on `reader` to the WaitSet.
  template <typename T>
  void attach(const dds::DataReader<T>& reader) {
    conds_.push_back(std::make_unique<dds::ReadCondition>(reader));
    ws_.attach(*conds_.back());
  }

  /// Event-driven inputs. A reader given to listen() (instead of attach()) runs the service's
  /// processing step in its data-available listener, on the Cyclone thread that received the
  /// sample, from the moment dispatch() installs it: a hop then costs what ddsperf's does
  /// (bench_rig [1b]: 13 us one-way, against 35 us when a WaitSet thread has to be woken).
  /// The step runs under the shell's mutex, so the main thread, which still waits for the
  /// stop signal, heartbeats and timeouts, calls the same step (and reads the state it
  /// shares) under lock(). An exception from the step in a listener stops the listeners and
  /// is rethrown by the next wait() in the main thread.
  template <typename T>
  void listen(dds::DataReader<T>& reader) {
    if (!c_.listener_dispatch) return attach(reader);
    listened_.push_back({[&reader](std::function<void()> fn) { reader.on_data_available(std::move(fn)); },
                         [&reader] { reader.remove_listener(); }});
  }
  /// Removes the listeners on destruction (declare it after every reader, writer and state the
  /// step uses, so it goes first when the scope unwinds).
  class Dispatch {
   public:
    explicit Dispatch(Shell* sh) : sh_(sh) {}
    Dispatch(Dispatch&& o) noexcept : sh_(o.sh_) { o.sh_ = nullptr; }
    Dispatch(const Dispatch&) = delete;
    Dispatch& operator=(const Dispatch&) = delete;
    ~Dispatch() {
      if (sh_) sh_->stop_dispatch();
    }

   private:
    Shell* sh_;
  };
  /// Installs `step` in the listeners of the listen()ed readers and runs it once (samples that
  /// came before).
  [[nodiscard]] Dispatch dispatch(std::function<void()> step);
  /// The main thread's call of the step (after a wait), under the mutex; rethrows a listener's
  /// failure instead of stepping again, and does nothing once the dispatch has stopped.
  void step();
  /// The mutex of the step: hold it to read what the step writes (do not call step() with it).
  std::unique_lock<std::mutex> lock() { return std::unique_lock<std::mutex>(step_mu_); }
  /// Waits up to `timeout`; false when the service should end (signal; or, with
  /// `end_with_plant`, the plant simulator's heartbeat says STOPPING/FAILED or it is gone).
  bool wait(std::chrono::nanoseconds timeout);
  void set_running() { hb_->set_state(hasel_SERVICE_RUNNING); }
  /// Makes the main thread's wait() return now (from a listener, say: "the run is complete").
  void wake() { wake_.trigger(); }
  /// Lockstep inactivity: an input arrived now.
  void input_seen() { last_input_ = monotonic_ns(); seen_input_ = true; }
  /// Throws PeerTimeout when no input came for peer_timeout_s (startup_timeout_s before the
  /// first one).
  void check_inactivity(const std::string& waiting_for) const;
  bool end_with_plant = true;
  std::string end_reason;

 private:
  const Common& c_;
  Signals& sig_;
  dds::DomainParticipant pp_;
  std::unique_ptr<HeartbeatPublisher> hb_;
  std::unique_ptr<PeerMonitor> peers_;
  dds::WaitSet ws_;
  dds::GuardCondition stop_;
  dds::GuardCondition wake_;
  std::unique_ptr<dds::ReadCondition> hb_cond_;
  std::vector<std::unique_ptr<dds::ReadCondition>> conds_;
  std::string plant_;
  int64_t last_input_ = 0, created_ = 0;
  bool seen_input_ = false;
  struct Listened {
    std::function<void(std::function<void()>)> install;
    std::function<void()> remove;
  };
  void stop_dispatch() noexcept;
  void step_locked_impl();  // under step_mu_
  std::vector<Listened> listened_;
  std::mutex step_mu_;
  std::function<void()> step_;
  bool dispatching_ = false;           // under step_mu_
  std::exception_ptr step_error_;      // under step_mu_
};

/// The tick of a lockstep sample time (times are tick * period).
inline uint64_t tick_of(int64_t sample_time_ns, int64_t period_ns) {
  return static_cast<uint64_t>((sample_time_ns + period_ns / 2) / period_ns);
}

}  // namespace hasel::service
