#include "hasel/service/args.hpp"

#include <CLI/CLI.hpp>
#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <iostream>
#include <utility>

#include "hasel/service/realtime.hpp"

namespace hasel::service {

namespace fs = std::filesystem;
using nlohmann::json;

const char* to_string(Mode m) { return m == Mode::kLockstep ? "lockstep" : "realtime"; }

namespace {
/// parse_args on CLI11: `run` parses `app`; --help prints and returns nullopt; a usage error
/// is passed to `on_error` (which exits or throws).
template <typename Run, typename OnError>
std::optional<Options> parse_service_args(const std::string& service,
                                          const std::string& description, Run run,
                                          OnError on_error) {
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
  auto* n =
      app.add_option("--actuator-count", actuator_count,
                     "serve actuators 0..N-1 (replaces the file's actuator keys for every service)")
          ->check(CLI::Range(1, static_cast<int>(kMaxActuators)))
          ->excludes(a);
  auto* m = app.add_option("--mode", mode, "lockstep | realtime (overrides the file)")
                ->check(CLI::IsMember({"lockstep", "realtime"}));
  auto* p = app.add_option("--partition", partition, "deployment partition: sim | rig | shadow");
  auto* s = app.add_option("--seed", seed, "noise seed (plant simulator)");
  app.add_option("--wait-for", o.wait_for,
                 "plant simulator: start the clock only once this heartbeat is RUNNING too "
                 "(repeatable; e.g. recorder)")
      ->allow_extra_args(false)
      ->check([](const std::string& v) {
        return v.empty() ? std::string("an empty heartbeat name") : std::string();
      });
  try {
    run(app);
    // Only the plant starts a clock: on any other service the option would do nothing.
    if (!o.wait_for.empty() && service != "plant_simulator")
      throw CLI::ValidationError("--wait-for",
                                 "the plant simulator's option (it starts the "
                                 "clock); " +
                                     service + " has no clock to hold");
  } catch (const CLI::CallForHelp& e) {
    std::cout << app.help();
    return std::nullopt;
  } catch (const CLI::ParseError& e) {
    on_error(app, e);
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
}  // namespace

std::optional<Options> parse_args(int argc, char** argv, const std::string& service,
                                  const std::string& description) {
  return parse_service_args(
      service, description, [&](CLI::App& app) { app.parse(argc, argv); },
      [](CLI::App& app, const CLI::ParseError& e) { std::exit(app.exit(e) == 0 ? 0 : 2); });
}

std::optional<Options> parse_args(const std::vector<std::string>& args, const std::string& service,
                                  const std::string& description) {
  return parse_service_args(
      service, description,
      [&](CLI::App& app) {
        std::vector<std::string> reversed(args.rbegin(), args.rend());  // CLI11's order
        app.parse(reversed);
      },
      [&](CLI::App&, const CLI::ParseError& e) { throw UsageError(service + ": " + e.what()); });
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
  return kind + "-" + std::to_string(actuators.front()) + "~" + std::to_string(actuators.back()) +
         "n" + std::to_string(actuators.size()) + "h" + hex;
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
    const auto n =
        c.integer("actuator_count", std::nullopt, 1, static_cast<int64_t>(kMaxActuators));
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
  if (std::adjacent_find(ids.begin(), ids.end()) != ids.end())
    c.fail("actuators", "duplicate actuator id");
  return ids;
}
}  // namespace

std::vector<uint32_t> actuators_of(const Config& root, const std::string& kind,
                                   std::optional<uint32_t> cli_actuator) {
  if (cli_actuator) return {*cli_actuator};
  if (auto s = actuator_keys(root.section(kind))) return *s;
  if (auto t = actuator_keys(root)) {
    if (root.has("actuator_id"))
      root.fail("actuator_id", "give either actuator_id or actuators/actuator_count");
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
  Common c{kind,
           "",
           0,
           "",
           0,
           {},
           std::nullopt,
           Mode::kLockstep,
           "sim",
           1e-3,
           1000000,
           20,
           5,
           true,
           std::move(root),
           Config(json::object(), o.config_path, kind, "."),
           deploy::HealthThresholds{},
           deploy::RealtimeOptions{}};
  const Config& r = c.root;
  c.section = r.section(kind);
  c.domain = static_cast<int>(r.integer("domain_id", 0, 0, 232));
  c.tag = r.string("tag", "");
  c.actuator = static_cast<uint32_t>(r.integer("actuator_id", 0, 0, 4294967294LL));
  const std::string mode = r.string("mode", "lockstep");
  if (mode != "lockstep" && mode != "realtime")
    r.fail("mode", "expected \"lockstep\" or \"realtime\"");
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
  try {
    c.health = deploy::health_of(r.raw());
  } catch (const deploy::HealthConfigError& e) {
    r.fail("health" + (e.key().empty() ? "" : "." + e.key()), e.problem());
  }
  for (char ch : c.tag) {
    if (!(std::isalnum(static_cast<unsigned char>(ch)) || ch == '_' || ch == '.' || ch == '-')) {
      r.fail("tag", "only [A-Za-z0-9_.-] allowed");
    }
  }
  // Before the participant: Cyclone's threads inherit the policy and the affinity.
  if (const deploy::RealtimeOptions rt = realtime_from_env(); rt.any())
    c.realtime = apply_realtime(rt, c.instance, std::cerr);
  return c;
}

}  // namespace hasel::service
