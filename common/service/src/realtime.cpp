#include "hasel/service/realtime.hpp"

#include <pthread.h>
#include <sched.h>
#include <sys/mman.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <cerrno>
#include <climits>
#include <cstdlib>
#include <cstring>
#include <future>
#include <stdexcept>
#include <vector>

namespace hasel::service {

namespace {

std::string why(int err) {
  std::string s = std::strerror(err);
  if (err == EPERM) s += ": needs root or the capability";
  return s;
}

// Set when a keeper could not be started: the ones already spinning end.
std::atomic<bool> keepers_stop{false};

// One SCHED_IDLE thread pinned to `cpu` that spins for the life of the process: the CPU never
// idles, so its virtual CPU never halts (deploy/realtime.hpp, keep_cpus_awake). The thread sets
// its own policy first (glibc's pthread_attr_setschedpolicy takes no SCHED_IDLE) and ends if
// that fails, so no spinner ever runs above SCHED_IDLE. A 64 KiB stack: mlockall locks every
// thread's stack, and the default 8 MB per spinner would be locked for nothing. Returns the
// error of the first call that failed, 0 if none.
int start_cpu_keeper(int cpu) {
  cpu_set_t set;
  CPU_ZERO(&set);
  CPU_SET(cpu, &set);
  pthread_attr_t attr;
  pthread_attr_init(&attr);
  int err = pthread_attr_setaffinity_np(&attr, sizeof set, &set);
  if (err == 0) err = pthread_attr_setdetachstate(&attr, PTHREAD_CREATE_DETACHED);
  if (err == 0) err = pthread_attr_setstacksize(&attr, std::max<size_t>(PTHREAD_STACK_MIN, 65536));
  // The thread owns the promise (and deletes it), this call the future: neither outlives what
  // it uses.
  auto* policy_set = new std::promise<int>;
  std::future<int> policy_err = policy_set->get_future();
  pthread_t t{};
  if (err == 0) {
    err = pthread_create(
        &t, &attr,
        [](void* arg) -> void* {
          sched_param sp{};
          const int e = sched_setscheduler(0, SCHED_IDLE, &sp) == 0 ? 0 : errno;
          auto* promise = static_cast<std::promise<int>*>(arg);
          promise->set_value(e);
          delete promise;
          if (e != 0) return nullptr;
          // No pause instruction. Measured with one: the probe's wake-ups came up to 51 ms late
          // and the watchdog tripped 2-6 times in 10 s, as bad as with no spinner; a hypervisor
          // may take a loop of pauses for a spinlock waiter and deschedule the virtual CPU
          // (pause-loop exiting).
          while (!keepers_stop.load(std::memory_order_relaxed)) {
          }
          return nullptr;
        },
        policy_set);
    if (err == 0) {
      err = policy_err.get();
    } else {
      delete policy_set;
    }
  } else {
    delete policy_set;
  }
  pthread_attr_destroy(&attr);
  return err;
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
  if (w.keep_cpus_awake) {
    // Before the policy is set: the keepers are SCHED_IDLE explicitly, not inherited.
    std::vector<int> cpus = in.cpus.empty() ? deploy::allowed_cpus() : in.cpus;
    std::string list;
    int err = 0;
    for (int c : cpus) {
      err = err != 0 ? err : start_cpu_keeper(c);
      list += (list.empty() ? "" : ",") + std::to_string(c);
    }
    if (err != 0 || cpus.empty()) {
      keepers_stop = true;  // the ones started end too
      log << p << "warning: keep_cpus_awake: a SCHED_IDLE spinner refused ("
          << (cpus.empty() ? std::string("no CPU in this process's affinity") : why(err))
          << "): the CPUs may idle\n";
      in.keep_cpus_awake = false;
    } else {
      log << p << "CPUs " << list << " kept awake (a SCHED_IDLE spinner each)\n";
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
