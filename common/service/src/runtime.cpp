#include "hasel/service/runtime.hpp"

#include <pthread.h>
#include <signal.h>
#include <time.h>
#include <unistd.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <utility>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>

#include "hasel/control/config_files.hpp"
#include "hasel/model/model_file.hpp"

namespace hasel::service {

namespace fs = std::filesystem;
using nlohmann::json;

// ------------------------------------------------------------------------------------------
// Config

Config Config::load(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw ConfigError(path, "(file)", "cannot open");
  json j;
  try {
    in >> j;
  } catch (const std::exception& e) {
    throw ConfigError(path, "(file)", std::string("invalid JSON: ") + e.what());
  }
  if (!j.is_object()) throw ConfigError(path, "(file)", "top level must be an object");
  return Config(std::move(j), path, "", fs::absolute(path).parent_path().string());
}

Config::Config(json j, std::string file, std::string prefix, std::string base_dir)
    : j_(std::move(j)), file_(std::move(file)), prefix_(std::move(prefix)), base_dir_(std::move(base_dir)) {}

const json* Config::find(const std::string& key) const {
  if (!j_.is_object()) return nullptr;
  auto it = j_.find(key);
  return it == j_.end() ? nullptr : &*it;
}

bool Config::has(const std::string& key) const { return find(key) != nullptr; }

Config Config::section(const std::string& key) const {
  const json* v = find(key);
  if (v && !v->is_object()) fail(key, "expected an object");
  return Config(v ? *v : json::object(), file_, key_name(key), base_dir_);
}

double Config::number(const std::string& key, std::optional<double> def, double min,
                      double max) const {
  const json* v = find(key);
  if (!v) {
    if (!def) fail(key, "missing (a number is required)");
    return *def;
  }
  if (!v->is_number()) fail(key, "expected a number, got " + v->dump());
  const double x = v->get<double>();
  if (!std::isfinite(x) || x < min || x > max) {
    fail(key, "value " + v->dump() + " outside [" + json(min).dump() + ", " + json(max).dump() + "]");
  }
  return x;
}

int64_t Config::integer(const std::string& key, std::optional<int64_t> def, int64_t min,
                        int64_t max) const {
  const json* v = find(key);
  if (!v) {
    if (!def) fail(key, "missing (an integer is required)");
    return *def;
  }
  if (!v->is_number_integer()) fail(key, "expected an integer, got " + v->dump());
  const int64_t x = v->get<int64_t>();
  if (x < min || x > max) {
    fail(key, "value " + v->dump() + " outside [" + std::to_string(min) + ", " + std::to_string(max) + "]");
  }
  return x;
}

bool Config::boolean(const std::string& key, std::optional<bool> def) const {
  const json* v = find(key);
  if (!v) {
    if (!def) fail(key, "missing (true/false is required)");
    return *def;
  }
  if (!v->is_boolean()) fail(key, "expected true or false, got " + v->dump());
  return v->get<bool>();
}

std::string Config::string(const std::string& key, std::optional<std::string> def) const {
  const json* v = find(key);
  if (!v) {
    if (!def) fail(key, "missing (a string is required)");
    return *def;
  }
  if (!v->is_string()) fail(key, "expected a string, got " + v->dump());
  return v->get<std::string>();
}

std::string Config::path(const std::string& key, std::optional<std::string> def) const {
  std::string p = string(key, def);
  if (p.empty()) return p;
  fs::path fp(p);
  if (fp.is_relative()) fp = fs::path(base_dir_) / fp;
  return fp.lexically_normal().string();
}

std::vector<std::string> Config::strings(const std::string& key,
                                         std::optional<std::vector<std::string>> def) const {
  const json* v = find(key);
  if (!v) {
    if (!def) fail(key, "missing (an array of strings is required)");
    return *def;
  }
  if (!v->is_array()) fail(key, "expected an array of strings");
  std::vector<std::string> out;
  for (const auto& e : *v) {
    if (!e.is_string()) fail(key, "expected an array of strings, got " + e.dump());
    out.push_back(e.get<std::string>());
  }
  return out;
}

void Config::allow_only(const std::vector<std::string>& allowed) const {
  if (!j_.is_object()) return;
  for (auto it = j_.begin(); it != j_.end(); ++it) {
    if (std::find(allowed.begin(), allowed.end(), it.key()) == allowed.end()) {
      fail(it.key(), "unknown key");
    }
  }
}

// ------------------------------------------------------------------------------------------
// Command line

const char* to_string(Mode m) { return m == Mode::kLockstep ? "lockstep" : "realtime"; }

std::optional<Options> parse_args(int argc, char** argv, const std::string& service,
                                  const std::string& description) {
  CLI::App app(description, service);
  Options o;
  int domain = 0;
  std::string tag, mode, partition;
  uint32_t actuator = 0, actuator_count = 0;
  uint64_t seed = 0;
  app.add_option("--config", o.config_path, "service configuration (JSON, see services/README.md)")
      ->required();
  auto* d = app.add_option("--domain", domain, "DDS domain id (overrides the file)");
  auto* t = app.add_option("--tag", tag, "discovery tag [A-Za-z0-9_.-] (isolates runs)");
  auto* a = app.add_option("--actuator", actuator, "actuator id (overrides the file)");
  auto* n = app.add_option("--actuator-count", actuator_count,
                           "serve actuators 0..N-1 (replaces the file's actuator keys for every service)")
                ->check(CLI::Range(1, static_cast<int>(kMaxActuators)))
                ->excludes(a);
  auto* m = app.add_option("--mode", mode, "lockstep | realtime (overrides the file)")
                ->check(CLI::IsMember({"lockstep", "realtime"}));
  auto* p = app.add_option("--partition", partition, "deployment partition: sim | rig | shadow");
  auto* s = app.add_option("--seed", seed, "noise seed (plant simulator)");
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    std::cout << app.help();
    return std::nullopt;
  } catch (const CLI::ParseError& e) {
    std::exit(app.exit(e) == 0 ? 0 : 2);
  }
  if (*d) o.domain = domain;
  if (*t) o.tag = tag;
  if (*a) o.actuator = actuator;
  if (*n) o.actuator_count = actuator_count;
  if (*m) o.mode = mode == "lockstep" ? Mode::kLockstep : Mode::kRealtime;
  if (*p) o.partition = partition;
  if (*s) o.seed = seed;
  return o;
}

std::string instance_name(const std::string& kind, uint32_t actuator) {
  return kind + "-" + std::to_string(actuator);
}

std::string instance_name(const std::string& kind, const std::vector<uint32_t>& actuators) {
  if (actuators.empty()) return kind;
  if (actuators.size() == 1) return instance_name(kind, actuators.front());
  if (actuators.back() - actuators.front() + 1 == actuators.size()) {
    return kind + "-" + std::to_string(actuators.front()) + ".." + std::to_string(actuators.back());
  }
  std::string s = kind + "-";
  for (size_t i = 0; i < actuators.size(); ++i) s += (i ? "+" : "") + std::to_string(actuators[i]);
  if (s.size() <= 63) return s;  // NAME_LEN of Heartbeat.service / CycleDone.service
  // Too long for the IDL bound: first, last, count and a hash of the set (FNV-1a), still the
  // same on every side that computes it.
  uint32_t h = 2166136261u;
  for (uint32_t a : actuators) {
    for (int b = 0; b < 4; ++b) h = (h ^ ((a >> (8 * b)) & 0xFFu)) * 16777619u;
  }
  char hex[9];
  std::snprintf(hex, sizeof hex, "%08x", h);
  return kind + "-" + std::to_string(actuators.front()) + "~" + std::to_string(actuators.back()) + "n" +
         std::to_string(actuators.size()) + "h" + hex;
}

std::optional<size_t> index_of(const std::vector<uint32_t>& actuators, uint32_t actuator) {
  const auto it = std::lower_bound(actuators.begin(), actuators.end(), actuator);
  if (it == actuators.end() || *it != actuator) return std::nullopt;
  return static_cast<size_t>(it - actuators.begin());
}

namespace {
// `actuators` / `actuator_count` of one object, or nullopt when it has neither.
std::optional<std::vector<uint32_t>> actuator_keys(const Config& c) {
  const bool list = c.has("actuators"), count = c.has("actuator_count");
  if (list && count) c.fail("actuator_count", "give either actuators or actuator_count, not both");
  std::vector<uint32_t> ids;
  if (count) {
    const auto n = c.integer("actuator_count", std::nullopt, 1, static_cast<int64_t>(kMaxActuators));
    for (int64_t i = 0; i < n; ++i) ids.push_back(static_cast<uint32_t>(i));
    return ids;
  }
  if (!list) return std::nullopt;
  const json& a = c.raw().at("actuators");
  if (!a.is_array() || a.empty() || a.size() > kMaxActuators) {
    c.fail("actuators", "expected a non-empty array of at most " + std::to_string(kMaxActuators) +
                            " actuator ids");
  }
  for (const auto& e : a) {
    if (!e.is_number_integer() || e.get<int64_t>() < 0 || e.get<int64_t>() > 4294967294LL) {
      c.fail("actuators", "expected actuator ids in [0, 4294967294], got " + e.dump());
    }
    ids.push_back(static_cast<uint32_t>(e.get<int64_t>()));
  }
  std::sort(ids.begin(), ids.end());
  if (std::adjacent_find(ids.begin(), ids.end()) != ids.end()) c.fail("actuators", "duplicate actuator id");
  return ids;
}
}  // namespace

std::vector<uint32_t> actuators_of(const Config& root, const std::string& kind,
                                   std::optional<uint32_t> cli_actuator) {
  if (cli_actuator) return {*cli_actuator};
  if (auto s = actuator_keys(root.section(kind))) return *s;
  if (auto t = actuator_keys(root)) {
    if (root.has("actuator_id")) root.fail("actuator_id", "give either actuator_id or actuators/actuator_count");
    return *t;
  }
  return {static_cast<uint32_t>(root.integer("actuator_id", 0, 0, 4294967294LL))};
}

namespace {
/// The file with its actuator keys (top level and every section) replaced by actuator_count n.
Config with_actuator_count(const Config& root, uint32_t n, const std::string& path) {
  json j = root.raw();
  for (auto& [key, value] : j.items()) {
    if (!value.is_object()) continue;
    for (const char* k : {"actuators", "actuator_count", "actuator_id"}) value.erase(k);
  }
  for (const char* k : {"actuators", "actuator_count", "actuator_id"}) j.erase(k);
  j["actuator_count"] = n;
  return Config(std::move(j), path, "", fs::absolute(path).parent_path().string());
}
}  // namespace

Common load_common(const Options& o, const std::string& kind) {
  Config root = Config::load(o.config_path);
  if (o.actuator_count) root = with_actuator_count(root, *o.actuator_count, o.config_path);
  Common c{kind, "", 0, "", 0, {}, std::nullopt, Mode::kLockstep, "sim", 1e-3, 1000000, 20, 5, true,
           std::move(root), Config(json::object(), o.config_path, kind, ".")};
  const Config& r = c.root;
  c.section = r.section(kind);
  c.domain = static_cast<int>(r.integer("domain_id", 0, 0, 232));
  c.tag = r.string("tag", "");
  c.actuator = static_cast<uint32_t>(r.integer("actuator_id", 0, 0, 4294967294LL));
  const std::string mode = r.string("mode", "lockstep");
  if (mode != "lockstep" && mode != "realtime") r.fail("mode", "expected \"lockstep\" or \"realtime\"");
  c.mode = mode == "lockstep" ? Mode::kLockstep : Mode::kRealtime;
  c.partition = r.string("partition", "sim");
  c.period_s = r.number("period_s", 1e-3, 1e-5, 1.0);
  c.startup_timeout_s = r.number("startup_timeout_s", 20, 0.1, 600);
  c.peer_timeout_s = r.number("peer_timeout_s", 5, 0.05, 600);
  const std::string dispatch = r.string("dispatch", "auto");
  if (dispatch != "auto" && dispatch != "listener" && dispatch != "waitset")
    r.fail("dispatch", "expected \"auto\", \"listener\" or \"waitset\"");
  if (o.domain) c.domain = *o.domain;
  if (o.tag) c.tag = *o.tag;
  c.cli_actuator = o.actuator;
  c.actuators = actuators_of(r, kind, o.actuator);
  c.actuator = c.actuators.front();
  if (o.mode) c.mode = *o.mode;
  if (o.partition) c.partition = *o.partition;
  // auto: listeners in lockstep; in real time the WaitSet thread, whose keep-last-1 caches drop
  // what an overloaded service cannot catch up with (listeners leave the backlog in the
  // socket: bench_fleet, 16 actuators at 1 kHz: loop p99 4.3 s and 21 % recorder loss, against
  // 23 ms and none with the WaitSet).
  c.listener_dispatch = dispatch == "listener" || (dispatch == "auto" && c.mode == Mode::kLockstep);
  c.period_ns = static_cast<int64_t>(std::llround(c.period_s * 1e9));
  c.instance = instance_name(kind, c.actuators);
  for (char ch : c.tag) {
    if (!(std::isalnum(static_cast<unsigned char>(ch)) || ch == '_' || ch == '.' || ch == '-')) {
      r.fail("tag", "only [A-Za-z0-9_.-] allowed");
    }
  }
  return c;
}

// ------------------------------------------------------------------------------------------
// Signals

namespace {
sigset_t handled_set() {
  sigset_t s;
  sigemptyset(&s);
  sigaddset(&s, SIGINT);
  sigaddset(&s, SIGTERM);
  sigaddset(&s, SIGUSR1);
  return s;
}
}  // namespace

Signals& Signals::install() {
  static Signals* s = [] {
    sigset_t set = handled_set();
    pthread_sigmask(SIG_BLOCK, &set, nullptr);
    return new Signals();  // lives until exit: the sigwait thread is detached at exit
  }();
  return *s;
}

Signals::Signals() {
  thread_ = std::thread([this] { run(); });
  thread_.detach();
}

Signals::~Signals() = default;

void Signals::run() {
  sigset_t set = handled_set();
  for (;;) {
    int sig = 0;
    if (sigwait(&set, &sig) != 0) continue;
    last_ = sig;
    if (sig == SIGUSR1) {
      usr1_ = true;
    } else {
      stop_ = true;
    }
    std::lock_guard<std::mutex> lk(mu_);
    if (wake_) {
      try {
        wake_->trigger();
      } catch (...) {
      }
    }
  }
}

void Signals::attach(dds::GuardCondition* wake) {
  std::lock_guard<std::mutex> lk(mu_);
  wake_ = wake;
}

void Signals::detach() {
  std::lock_guard<std::mutex> lk(mu_);
  wake_ = nullptr;
}

void Signals::request_stop() {
  stop_ = true;
  std::lock_guard<std::mutex> lk(mu_);
  if (wake_) wake_->trigger();
}

// ------------------------------------------------------------------------------------------
// Clocks

int64_t realtime_ns() {
  timespec ts{};
  clock_gettime(CLOCK_REALTIME, &ts);
  return int64_t{ts.tv_sec} * 1000000000 + ts.tv_nsec;
}

int64_t monotonic_ns() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return int64_t{ts.tv_sec} * 1000000000 + ts.tv_nsec;
}

// ------------------------------------------------------------------------------------------
// Heartbeat

HeartbeatPublisher::HeartbeatPublisher(const dds::DomainParticipant& pp, std::string instance,
                                       double rate_Hz)
    : topic_(pp), writer_(pp, topic_), instance_(std::move(instance)), t0_(monotonic_ns()),
      rate_Hz_(rate_Hz) {
  publish();
  thread_ = std::thread([this] {
    const auto dt = std::chrono::nanoseconds(static_cast<int64_t>(1e9 / rate_Hz_));
    auto next = std::chrono::steady_clock::now();
    while (!quit_) {
      next += dt;
      while (!quit_ && std::chrono::steady_clock::now() < next) {
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
      }
      if (!quit_) publish();
    }
  });
}

HeartbeatPublisher::~HeartbeatPublisher() { stop(); }

void HeartbeatPublisher::stop() {
  quit_ = true;
  if (thread_.joinable()) thread_.join();
}

void HeartbeatPublisher::set_state(hasel_ServiceState s) {
  if (state_.exchange(s) != s) publish();
}

void HeartbeatPublisher::publish() {
  std::lock_guard<std::mutex> lk(mu_);
  msg::Heartbeat hb{};
  hb.seq = seq_++;
  hb.sample_time_ns = realtime_ns();
  hb.source_time_ns = hb.sample_time_ns;
  dds::set_string_truncated(hb.service, instance_);
  hb.state = state_.load();
  hb.pid = static_cast<int32_t>(getpid());
  hb.uptime_ns = monotonic_ns() - t0_;
  try {
    writer_.write(hb);
  } catch (const std::exception& e) {
    std::cerr << instance_ << ": heartbeat: " << e.what() << "\n";
  }
}

PeerMonitor::PeerMonitor(const dds::DomainParticipant& pp)
    : topic_(pp), reader_(pp, topic_, dds::qos_for(dds::Profile::kStatus).keep_last(4)) {}

PeerMonitor::Peer* PeerMonitor::find(const std::string& name) {
  for (auto& p : peers_) {
    if (p.first == name) return &p.second;
  }
  return nullptr;
}
const PeerMonitor::Peer* PeerMonitor::find(const std::string& name) const {
  for (const auto& p : peers_) {
    if (p.first == name) return &p.second;
  }
  return nullptr;
}

void PeerMonitor::poll() {
  for (const auto& s : reader_.take_with_info()) {
    const std::string name(dds::get_string(s.data.service));
    Peer* p = find(name);
    if (!p) {
      peers_.push_back({name, Peer{}});
      p = &peers_.back().second;
    }
    if (s.info.valid_data) {
      p->state = s.data.state;
      p->gone = false;
    } else if (s.info.instance_state != dds::InstanceState::kAlive) {
      p->gone = true;
    }
  }
}

bool PeerMonitor::running(const std::string& instance) const {
  const Peer* p = find(instance);
  return p && !p->gone && p->state == hasel_SERVICE_RUNNING;
}

bool PeerMonitor::ended(const std::string& instance) const {
  const Peer* p = find(instance);
  return p && (p->gone || p->state == hasel_SERVICE_STOPPING || p->state == hasel_SERVICE_FAILED);
}

std::vector<std::string> PeerMonitor::missing(const std::vector<std::string>& instances) const {
  std::vector<std::string> out;
  for (const auto& i : instances) {
    if (!running(i)) out.push_back(i);
  }
  return out;
}

bool wait_until(const std::function<bool()>& ready, double timeout_s, const Signals& sig) {
  const int64_t deadline = monotonic_ns() + static_cast<int64_t>(timeout_s * 1e9);
  while (!ready()) {
    if (sig.stop_requested() || monotonic_ns() >= deadline) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  return true;
}

// ------------------------------------------------------------------------------------------
// Statistics

LatencyStats::LatencyStats() : hist_((64 - kSubBits + 1) << kSubBits, 0) {}

size_t LatencyStats::bucket_of(uint64_t v) {
  constexpr uint64_t kSub = uint64_t{1} << kSubBits;
  if (v < kSub) return static_cast<size_t>(v);
  const int e = 63 - __builtin_clzll(v);  // floor(log2 v) >= kSubBits
  const uint64_t sub = (v >> (e - kSubBits)) - kSub;
  return static_cast<size_t>((static_cast<uint64_t>(e - kSubBits + 1) << kSubBits) + sub);
}

int64_t LatencyStats::bucket_mid(size_t b) {
  constexpr size_t kSub = size_t{1} << kSubBits;
  if (b < kSub) return static_cast<int64_t>(b);
  const int shift = static_cast<int>(b >> kSubBits) - 1;  // e - kSubBits
  const uint64_t lower = (kSub + (b & (kSub - 1))) << shift;
  return static_cast<int64_t>(lower + ((uint64_t{1} << shift) >> 1));
}

void LatencyStats::add(int64_t latency_ns, int64_t deadline_ns) {
  const size_t b = bucket_of(static_cast<uint64_t>(std::max<int64_t>(latency_ns, 0)));
  ++hist_[b];
  lo_ = std::min(lo_, b);
  hi_ = std::max(hi_, b);
  max_ = n_ == 0 ? latency_ns : std::max(max_, latency_ns);
  ++n_;
  if (deadline_ns > 0 && latency_ns > deadline_ns) ++misses_;
}

int64_t LatencyStats::percentile(double p) const {
  if (n_ == 0) return 0;
  // Rank of the order statistic (0-based), as std::nth_element would pick it.
  const auto k = static_cast<uint64_t>(std::clamp(p, 0.0, 1.0) * static_cast<double>(n_ - 1));
  uint64_t seen = 0;
  for (size_t b = lo_; b <= hi_; ++b) {
    seen += hist_[b];
    if (seen > k) return std::min(bucket_mid(b), max_);
  }
  return max_;
}

json LatencyStats::summary() const {
  return {{"count", n_},
          {"deadline_misses", misses_},
          {"p50_us", static_cast<double>(p50()) / 1e3},
          {"p99_us", static_cast<double>(p99()) / 1e3},
          {"max_us", static_cast<double>(max_) / 1e3}};
}

int64_t PeriodicSchedule::tick(int64_t now, LatencyStats* stats) {
  const int64_t late = now - next_;
  if (stats) stats->add(late, period_);
  next_ += period_;
  if (now - next_ > 20 * period_) next_ = now + period_;
  return late;
}

void print_summary(const std::string& instance, const json& j) {
  std::cerr << instance << " summary " << j.dump() << std::endl;
}

int run_main(const std::string& service, const std::function<int()>& body) {
  try {
    return body();
  } catch (const ConfigError& e) {
    std::cerr << service << ": configuration error: " << e.what() << std::endl;
    return 2;
  } catch (const control::ConfigFileError& e) {
    std::cerr << service << ": configuration error: " << e.what() << std::endl;
    return 2;
  } catch (const model::ModelFileError& e) {
    std::cerr << service << ": configuration error: " << e.what() << std::endl;
    return 2;
  } catch (const PeerTimeout& e) {
    std::cerr << service << ": peer timeout: " << e.what() << std::endl;
    return 3;
  } catch (const std::exception& e) {
    std::cerr << service << ": error: " << e.what() << std::endl;
    return 1;
  }
}

// ------------------------------------------------------------------------------------------
// Shell

namespace {
dds::DomainParticipant make_pp(const Common& c) {
  const auto domain = static_cast<dds_domainid_t>(c.domain);
  // CYCLONEDDS_URI set (the launcher, compose, a two-host deployment): Cyclone's configuration
  // from there, e.g. another interface and unicast peers; --tag / "tag" still separates runs.
  // Unset: the loopback-only configuration (loopback_config_xml), nothing leaves 127.0.0.1.
  if (const char* uri = std::getenv("CYCLONEDDS_URI"); uri != nullptr && *uri != '\0') {
    std::string config = uri;
    if (!c.tag.empty()) {
      config += ",<CycloneDDS><Domain Id=\"any\"><Discovery><Tag>" + c.tag +
                "</Tag></Discovery></Domain></CycloneDDS>";
    }
    return dds::DomainParticipant(dds::Domain::acquire(domain, config));
  }
  dds::LoopbackOptions net;
  net.tag = c.tag;
  return dds::make_loopback_participant(domain, net);
}
}  // namespace

Shell::Shell(const Common& c, Signals& sig)
    : c_(c), sig_(sig), pp_(make_pp(c)),
      hb_(std::make_unique<HeartbeatPublisher>(pp_, c.instance)),
      peers_(std::make_unique<PeerMonitor>(pp_)), ws_(pp_), stop_(pp_), wake_(pp_),
      plant_(instance_name("plant_simulator", actuators_of(c.root, "plant_simulator", c.cli_actuator))),
      created_(monotonic_ns()) {
  hb_cond_ = std::make_unique<dds::ReadCondition>(peers_->reader());
  ws_.attach(*hb_cond_);
  ws_.attach(stop_);
  ws_.attach(wake_);
  sig_.attach(&stop_);
  if (sig_.stop_requested()) stop_.trigger();
}

Shell::~Shell() {
  sig_.detach();
  if (hb_) {
    hb_->set_state(hasel_SERVICE_STOPPING);
    hb_->stop();
  }
}

Shell::Dispatch Shell::dispatch(std::function<void()> step) {
  Dispatch guard(this);  // first: a throw below (an install, the first step) removes the listeners
  {
    std::lock_guard<std::mutex> lk(step_mu_);
    step_ = std::move(step);
    dispatching_ = true;
  }
  for (auto& l : listened_) {
    l.install([this] {
      std::lock_guard<std::mutex> lk(step_mu_);
      if (!dispatching_) return;
      try {
        step_();
      } catch (...) {
        step_error_ = std::current_exception();
        dispatching_ = false;
        try {
          wake_.trigger();  // the main thread's wait() rethrows
        } catch (...) {
          // Cyclone refused (entity gone): the next wait() still finds the error
        }
      }
    });
  }
  step_locked_impl();
  return guard;
}

void Shell::step() {
  std::lock_guard<std::mutex> lk(step_mu_);
  step_locked_impl();
}

void Shell::step_locked_impl() {
  // A listener's step failed: its error, not another step on half-updated state.
  if (step_error_) std::rethrow_exception(std::exchange(step_error_, nullptr));
  if (dispatching_) step_();
}

void Shell::stop_dispatch() noexcept {
  {
    std::lock_guard<std::mutex> lk(step_mu_);
    dispatching_ = false;
  }
  for (auto& l : listened_) l.remove();  // returns once no listener call is running
}

bool Shell::wait(std::chrono::nanoseconds timeout) {
  {
    std::lock_guard<std::mutex> lk(step_mu_);
    if (step_error_) std::rethrow_exception(std::exchange(step_error_, nullptr));
  }
  if (sig_.stop_requested()) {
    end_reason = "signal " + std::to_string(sig_.last_signal());
    return false;
  }
  ws_.wait(timeout);
  if (wake_.triggered()) wake_.reset_trigger();
  {
    std::lock_guard<std::mutex> lk(step_mu_);
    if (step_error_) std::rethrow_exception(std::exchange(step_error_, nullptr));
  }
  if (sig_.stop_requested()) {
    end_reason = "signal " + std::to_string(sig_.last_signal());
    return false;
  }
  peers_->poll();
  if (end_with_plant && peers_->ended(plant_)) {
    end_reason = "plant simulator ended";
    return false;
  }
  return true;
}

void Shell::check_inactivity(const std::string& waiting_for) const {
  const int64_t now = monotonic_ns();
  if (!seen_input_) {
    if (now - created_ > static_cast<int64_t>(c_.startup_timeout_s * 1e9)) {
      throw PeerTimeout(c_.instance + ": no " + waiting_for + " within startup_timeout_s = " +
                        std::to_string(c_.startup_timeout_s) + " s");
    }
  } else if (now - last_input_ > static_cast<int64_t>(c_.peer_timeout_s * 1e9)) {
    throw PeerTimeout(c_.instance + ": no " + waiting_for + " for peer_timeout_s = " +
                      std::to_string(c_.peer_timeout_s) + " s (peer dead?)");
  }
}

}  // namespace hasel::service
