#include "hasel/service/realtime.hpp"

#include <sched.h>
#include <sys/mman.h>

#include <cerrno>
#include <cstdlib>
#include <cstring>
#include <stdexcept>

namespace hasel::service {

namespace {

std::string why(int err) {
  std::string s = std::strerror(err);
  if (err == EPERM) s += ": needs root or the capability";
  return s;
}

}  // namespace

deploy::RealtimeOptions realtime_from_env() {
  const char* v = std::getenv(deploy::kRealtimeEnv);
  if (v == nullptr || *v == '\0') return {};
  const nlohmann::json j = nlohmann::json::parse(v, nullptr, false);
  if (j.is_discarded())
    throw std::runtime_error(std::string(deploy::kRealtimeEnv) + ": not JSON: " + v);
  try {
    return deploy::parse_realtime(j);
  } catch (const deploy::RealtimeConfigError& e) {
    throw std::runtime_error(std::string(deploy::kRealtimeEnv) + ": " + e.what());
  }
}

deploy::RealtimeOptions apply_realtime(const deploy::RealtimeOptions& w, const std::string& who,
                                       std::ostream& log) {
  deploy::RealtimeOptions in = w;
  const std::string p = who + ": realtime: ";
  if (!w.cpus.empty()) {
    cpu_set_t set;
    CPU_ZERO(&set);
    std::string list;
    for (int c : w.cpus) {
      CPU_SET(c, &set);
      list += (list.empty() ? "" : ",") + std::to_string(c);
    }
    if (sched_setaffinity(0, sizeof set, &set) != 0) {
      log << p << "warning: CPU affinity " << list << " refused (" << why(errno)
          << "): running on any CPU\n";
      in.cpus.clear();
    } else {
      log << p << "CPU affinity " << list << "\n";
    }
  }
  if (w.policy != deploy::SchedPolicy::kOther) {
    const int pol = w.policy == deploy::SchedPolicy::kFifo ? SCHED_FIFO : SCHED_RR;
    const char* name = w.policy == deploy::SchedPolicy::kFifo ? "SCHED_FIFO" : "SCHED_RR";
    sched_param sp{};
    sp.sched_priority = w.priority;
    if (sched_setscheduler(0, pol, &sp) != 0) {
      log << p << "warning: " << name << " priority " << w.priority << " refused (" << why(errno)
          << ", CAP_SYS_NICE): running SCHED_OTHER\n";
      in.policy = deploy::SchedPolicy::kOther;
    } else {
      log << p << name << " priority " << w.priority << "\n";
    }
  }
  if (w.mlockall) {
    if (mlockall(MCL_CURRENT | MCL_FUTURE) != 0) {
      log << p << "warning: mlockall refused (" << why(errno)
          << ", CAP_IPC_LOCK or RLIMIT_MEMLOCK): memory not locked\n";
      in.mlockall = false;
    } else {
      log << p << "memory locked (mlockall)\n";
    }
  }
  if (w.timer == deploy::TimerKind::kClockNanosleep)
    log << p << "periods timed by absolute clock_nanosleep\n";
  log << std::flush;
  return in;
}

}  // namespace hasel::service
