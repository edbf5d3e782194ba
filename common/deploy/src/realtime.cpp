#include "hasel/deploy/realtime.hpp"

#include <sched.h>

#include <set>

namespace hasel::deploy {

using nlohmann::json;

const char* to_string(SchedPolicy p) {
  switch (p) {
    case SchedPolicy::kFifo:
      return "fifo";
    case SchedPolicy::kRr:
      return "rr";
    default:
      return "other";
  }
}

const char* to_string(TimerKind t) {
  return t == TimerKind::kClockNanosleep ? "clock_nanosleep" : "waitset";
}

RealtimeOptions parse_realtime(const json& s) {
  if (!s.is_object()) throw RealtimeConfigError("", "expected an object, got " + s.dump());
  static const std::set<std::string> kKeys = {"policy", "priority",    "mlockall",       "cpus",
                                              "timer",  "description", "keep_cpus_awake"};
  for (const auto& [k, v] : s.items()) {
    if (!kKeys.count(k)) {
      std::string list;
      for (const auto& a : kKeys) list += (list.empty() ? "" : ", ") + a;
      throw RealtimeConfigError(k, "unknown key (allowed: " + list + ")");
    }
  }
  RealtimeOptions o;
  if (s.contains("policy")) {
    const json& v = s["policy"];
    const std::string p = v.is_string() ? v.get<std::string>() : "";
    if (p == "other")
      o.policy = SchedPolicy::kOther;
    else if (p == "fifo")
      o.policy = SchedPolicy::kFifo;
    else if (p == "rr")
      o.policy = SchedPolicy::kRr;
    else
      throw RealtimeConfigError("policy",
                                "expected \"other\", \"fifo\" or \"rr\", got " + v.dump());
  }
  if (s.contains("priority")) {
    const json& v = s["priority"];
    if (!v.is_number_integer() || v.get<int64_t>() < 1 || v.get<int64_t>() > 99)
      throw RealtimeConfigError("priority", "expected an integer in 1..99, got " + v.dump());
    o.priority = v.get<int>();
  }
  if (s.contains("mlockall")) {
    if (!s["mlockall"].is_boolean())
      throw RealtimeConfigError("mlockall", "expected true or false, got " + s["mlockall"].dump());
    o.mlockall = s["mlockall"].get<bool>();
  }
  if (s.contains("cpus")) {
    const json& v = s["cpus"];
    if (!v.is_array()) throw RealtimeConfigError("cpus", "expected an array of CPU ids");
    for (const auto& c : v) {
      if (!c.is_number_integer() || c.get<int64_t>() < 0 || c.get<int64_t>() > 1023)
        throw RealtimeConfigError("cpus", "expected CPU ids in 0..1023, got " + c.dump());
      o.cpus.push_back(c.get<int>());
    }
  }
  if (s.contains("keep_cpus_awake")) {
    if (!s["keep_cpus_awake"].is_boolean())
      throw RealtimeConfigError("keep_cpus_awake",
                                "expected true or false, got " + s["keep_cpus_awake"].dump());
    o.keep_cpus_awake = s["keep_cpus_awake"].get<bool>();
  }
  if (s.contains("timer")) {
    const json& v = s["timer"];
    const std::string t = v.is_string() ? v.get<std::string>() : "";
    if (t == "waitset")
      o.timer = TimerKind::kWaitSet;
    else if (t == "clock_nanosleep")
      o.timer = TimerKind::kClockNanosleep;
    else
      throw RealtimeConfigError("timer",
                                "expected \"waitset\" or \"clock_nanosleep\", got " + v.dump());
  }
  return o;
}

json to_json(const RealtimeOptions& o) {
  return {{"policy", to_string(o.policy)}, {"priority", o.priority},
          {"mlockall", o.mlockall},        {"cpus", o.cpus},
          {"timer", to_string(o.timer)},   {"keep_cpus_awake", o.keep_cpus_awake}};
}

std::vector<int> allowed_cpus() {
  cpu_set_t set;
  CPU_ZERO(&set);
  std::vector<int> cpus;
  if (sched_getaffinity(0, sizeof set, &set) != 0) return cpus;
  for (int c = 0; c < CPU_SETSIZE; ++c)
    if (CPU_ISSET(c, &set)) cpus.push_back(c);
  return cpus;
}

}  // namespace hasel::deploy
