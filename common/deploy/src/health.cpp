#include "hasel/deploy/health.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <set>

namespace hasel::deploy {

using nlohmann::json;

namespace {

double finite_number(const json& s, const std::string& k, double def, double max) {
  if (!s.contains(k)) return def;
  const json& v = s[k];
  if (!v.is_number()) throw HealthConfigError(k, "expected a number, got " + v.dump());
  const double x = v.get<double>();
  if (!std::isfinite(x) || x < 0 || x > max) {
    char b[96];
    std::snprintf(b, sizeof b, "expected a finite number in [0, %g], got ", max);
    throw HealthConfigError(k, b + v.dump());
  }
  return x;
}

uint64_t count(const json& s, const std::string& k, uint64_t def) {
  if (!s.contains(k)) return def;
  const json& v = s[k];
  if (!v.is_number_integer() || v.get<int64_t>() < 0)
    throw HealthConfigError(k, "expected a count (an integer >= 0), got " + v.dump());
  return v.get<uint64_t>();
}

std::string fmt(double v) {
  char b[48];
  std::snprintf(b, sizeof b, "%.6g", v);
  return b;
}

}  // namespace

HealthThresholds parse_health(const json& s) {
  if (!s.is_object()) throw HealthConfigError("", "expected an object, got " + s.dump());
  static const std::set<std::string> kKeys = {"max_deadline_miss_fraction",
                                              "max_watchdog_trips",
                                              "max_stale_commands",
                                              "max_recorder_lost_fraction",
                                              "max_tracking_rms_m",
                                              "max_security_refusals",
                                              "enforce"};
  for (const auto& [k, v] : s.items()) {
    if (!kKeys.count(k)) {
      std::string list;
      for (const auto& a : kKeys) list += (list.empty() ? "" : ", ") + a;
      throw HealthConfigError(k, "unknown key (allowed: " + list + ")");
    }
  }
  HealthThresholds t;
  t.max_deadline_miss_fraction =
      finite_number(s, "max_deadline_miss_fraction", t.max_deadline_miss_fraction, 1);
  t.max_watchdog_trips = count(s, "max_watchdog_trips", t.max_watchdog_trips);
  t.max_stale_commands = count(s, "max_stale_commands", t.max_stale_commands);
  t.max_recorder_lost_fraction =
      finite_number(s, "max_recorder_lost_fraction", t.max_recorder_lost_fraction, 1);
  t.max_tracking_rms_m = finite_number(s, "max_tracking_rms_m", t.max_tracking_rms_m, 1);
  t.max_security_refusals = count(s, "max_security_refusals", t.max_security_refusals);
  if (s.contains("enforce")) {
    if (!s["enforce"].is_boolean())
      throw HealthConfigError("enforce", "expected true or false, got " + s["enforce"].dump());
    t.enforce = s["enforce"].get<bool>();
  }
  return t;
}

HealthThresholds health_of(const json& config) {
  if (!config.is_object() || !config.contains("health")) return {};
  return parse_health(config["health"]);
}

void Verdict::add_summary(const std::string& instance, const json& summary,
                          const HealthThresholds& t) {
  if (!summary.is_object()) {
    add_missing(instance + " summary");
    return;
  }
  const bool realtime = summary.value("mode", std::string()) == "realtime";
  for (const auto& [k, v] : summary.items()) {
    // Real-time statistics (LatencyStats::summary): misses against their samples. Lockstep
    // statistics have no deadline (the sample clock waits).
    if (realtime && v.is_object() && v.contains("deadline_misses") && v.contains("count") &&
        v["count"].is_number() && v["count"].get<double>() > 0) {
      add({instance + " " + k + " deadline misses",
           v["deadline_misses"].get<double>() / v["count"].get<double>(),
           t.max_deadline_miss_fraction, "fraction"});
    }
  }
  // An e-stop is no failure of its own (an operator or a fault asked for 0 V), but what
  // follows it is: the tracking after it is the latch's, not the controller's. Said, so a
  // failed tracking check is read with it.
  if (const auto it = summary.find("estop"); it != summary.end() && it->is_boolean() && *it)
    add_note(instance +
             " was e-stopped: its output was held at 0 V from the stop to the end of the run");
  if (summary.contains("watchdog_trips") && summary["watchdog_trips"].is_number()) {
    double trips = summary["watchdog_trips"].get<double>();
    // A trip still in force at the amplifier's exit is forgiven only when the run's own end
    // caused it: it tripped at most kEndTripWindowS before the end (the commands stopped
    // because the plant did). One that began mid-run and lasted to the exit counts, and so
    // does one whose time is not reported.
    double forgiven = 0;
    const auto it = summary.find("watchdog_at_exit_before_end_s");
    if (it != summary.end() && it->is_array()) {
      for (const auto& b : *it) {
        if (b.is_number() && b.get<double>() <= kEndTripWindowS) forgiven += 1;
      }
    }
    trips -= std::min(trips, forgiven);
    add({instance + " watchdog trips", trips, static_cast<double>(t.max_watchdog_trips), ""});
  }
  if (summary.contains("rejected_time") && summary["rejected_time"].is_number()) {
    add({instance + " stale commands", summary["rejected_time"].get<double>(),
         static_cast<double>(t.max_stale_commands), ""});
  }
  // What DDS Security refused (a secured service's "security" block, dds::SecurityMonitor):
  // the protection held, but someone tried, and the run must not pass as if nobody had.
  if (const auto it = summary.find("security"); it != summary.end() && it->is_object()) {
    const json& sec = *it;
    const double limit = static_cast<double>(t.max_security_refusals);
    if (sec.contains("refused_participants") && sec["refused_participants"].is_number()) {
      add({instance + " DDS Security refused participants (unauthenticated " +
               sec.value("unauthenticated", json(0)).dump() + ", not authenticated " +
               sec.value("not_authenticated", json(0)).dump() + "; named in its log)",
           sec["refused_participants"].get<double>(), limit, ""});
    }
    if (sec.contains("refused_endpoints") && sec["refused_endpoints"].is_number()) {
      add({instance + " DDS Security refused remote writers/readers",
           sec["refused_endpoints"].get<double>(), limit, ""});
    }
  }
}

void Verdict::add_recorder_losses(const std::vector<TopicLoss>& topics,
                                  const std::vector<std::string>& expected,
                                  const HealthThresholds& t) {
  std::set<std::string> seen;
  for (const TopicLoss& l : topics) {
    seen.insert(l.topic);
    const double should = static_cast<double>(l.lost) + static_cast<double>(l.received);
    add({"recorder lost samples of " + l.topic + " (" + std::to_string(l.lost) + " of " +
             fmt(should) + ")",
         should > 0 ? static_cast<double>(l.lost) / should : 1.0, t.max_recorder_lost_fraction,
         "fraction"});
  }
  for (const std::string& e : expected) {
    if (seen.count(e)) continue;
    // Not one row of a topic a service of the run writes: all of it lost.
    add({"recorder lost samples of " + e + " (no row recorded)", 1.0, t.max_recorder_lost_fraction,
         "fraction"});
  }
}

void Verdict::add_tracking_rms(double rms_m, const HealthThresholds& t, const std::string& what) {
  // A non-finite trace (NaN) fails: it is taken as infinite.
  add({what, std::isfinite(rms_m) ? rms_m : INFINITY, t.max_tracking_rms_m, "m"});
}

bool Verdict::pass() const {
  // A verdict that checked nothing (no summary found, nothing recorded) has judged nothing.
  if (!missing_.empty() || checks_.empty()) return false;
  for (const auto& c : checks_) {
    if (!c.ok()) return false;
  }
  return true;
}

json Verdict::to_json() const {
  json ex = json::array();
  for (const auto& c : checks_) {
    if (!c.ok())
      ex.push_back({{"what", c.what}, {"value", c.value}, {"limit", c.limit}, {"unit", c.unit}});
  }
  json j = {{"pass", pass()}, {"exceeded", ex}, {"missing", missing_}, {"checks", checks_.size()}};
  if (!notes_.empty()) j["notes"] = notes_;
  return j;
}

std::vector<std::string> Verdict::lines(const std::string& who) const {
  std::vector<std::string> out;
  if (pass()) {
    out.push_back(who + ": health: PASS (" + std::to_string(checks_.size()) +
                  " checks within the thresholds)");
    for (const auto& n : notes_) out.push_back(who + ":   note: " + n);
    return out;
  }
  out.push_back(who + ": health: FAIL");
  for (const auto& n : notes_) out.push_back(who + ":   note: " + n);
  if (checks_.empty() && missing_.empty())
    out.push_back(who + ":   nothing was checked (no figure found to judge)");
  for (const auto& c : checks_) {
    if (!c.ok())
      out.push_back(who + ":   " + c.what + " = " + fmt(c.value) +
                    (c.unit.empty() || c.unit == "fraction" ? "" : " " + c.unit) + " > " +
                    fmt(c.limit) + (c.unit == "fraction" ? " (fraction)" : ""));
  }
  for (const auto& m : missing_) out.push_back(who + ":   " + m + ": not found (cannot judge)");
  return out;
}

}  // namespace hasel::deploy
