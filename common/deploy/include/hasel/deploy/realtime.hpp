// Real-time options of a deployment's services (the `realtime` section of a deployment file;
// docs/rig.md, "Real time on a loaded machine"):
//   policy    "other" (default: the kernel's time sharing) | "fifo" (SCHED_FIFO) | "rr"
//             (SCHED_RR): the scheduling class of every thread of the service (Cyclone's
//             receive threads included: the policy is set before the participant exists)
//   priority  1..99, the static priority of fifo / rr                                    80
//   mlockall  true: mlockall(MCL_CURRENT | MCL_FUTURE), no page fault in the loop     false
//   cpus      [ids]: the CPUs the service may run on (sched_setaffinity)         [] (any)
//   timer     "waitset" (default: the WaitSet's timed wait to the next period) |
//             "clock_nanosleep" (absolute clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME) to the
//             period's deadline, then the WaitSet polled)
//   keep_cpus_awake  true: one SCHED_IDLE thread per CPU (of `cpus`, else every one this
//             process may run on) spins, so that no CPU idles                          false
//             Why: on a virtual machine a CPU that idles halts its virtual CPU, and the
//             hypervisor may wake it late. Measured on the 2-core CI machine: a core sat idle
//             for 23 ms while a SCHED_FIFO 99 thread's 1 ms timer was due on it (perf sched
//             timehist); over 7 paired 10 s runs of the real-time rig the watchdog tripped 13
//             times without the option and 3 times with it (bench_rig --host-stalls; docs/rig.md,
//             "Real time on a loaded machine"). The spinners get a CPU only when nothing else
//             wants it (bar SCHED_IDLE's small share against SCHED_OTHER); the cost is the
//             cores reading 100 % busy.
// `hasel launch` and `hasel compose` hand the section to each of the five services as the
// environment variable HASEL_REALTIME (the section as JSON); the service applies it at start
// (hasel/service/realtime.hpp), and where the capability is missing (no CAP_SYS_NICE, no
// CAP_IPC_LOCK, a CPU not there) it warns, naming the option and the error, and runs without it.
#pragma once

#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <vector>

#include "hasel/deploy/section_error.hpp"

namespace hasel::deploy {

enum class SchedPolicy { kOther, kFifo, kRr };
enum class TimerKind { kWaitSet, kClockNanosleep };

struct RealtimeOptions {
  SchedPolicy policy = SchedPolicy::kOther;
  int priority = 80;
  bool mlockall = false;
  std::vector<int> cpus;
  TimerKind timer = TimerKind::kWaitSet;
  bool keep_cpus_awake = false;
  bool any() const {
    return policy != SchedPolicy::kOther || mlockall || !cpus.empty() ||
           timer != TimerKind::kWaitSet || keep_cpus_awake;
  }
};

/// A bad `realtime` section: `key` is the member ("priority"), `what` the problem.
class RealtimeConfigError : public SectionConfigError {
 public:
  RealtimeConfigError(std::string key, const std::string& what)
      : SectionConfigError("realtime", std::move(key), what) {}
};

/// Unknown keys, wrong types and values out of range throw RealtimeConfigError.
RealtimeOptions parse_realtime(const nlohmann::json& section);
nlohmann::json to_json(const RealtimeOptions& o);
const char* to_string(SchedPolicy p);
const char* to_string(TimerKind t);

/// The CPUs this process may run on (its affinity mask, sched_getaffinity), ascending; the ids
/// need not be 0..n-1 (a cpuset, an offline CPU).
std::vector<int> allowed_cpus();

/// The environment variable that carries the section to a service.
inline constexpr const char* kRealtimeEnv = "HASEL_REALTIME";

}  // namespace hasel::deploy
