// HostStallProbe: what the host itself did to real-time threads during a test. One thread per
// CPU this process may run on, pinned to it, at SCHED_FIFO 99 (above every rig service, which
// run at 80), wakes every 1 ms on an absolute CLOCK_MONOTONIC schedule and records each wake-up
// later than a threshold. Nothing in the rig can delay such a thread; what does (a
// non-preemptible kernel path on its CPU, the hypervisor waking or running the virtual CPU
// late) delays the rig's loop as well. A test can thus tell a loss its scenario caused from one
// the host did (tests/integration/test_safe_state.cpp), and `bench_rig --host-stalls` measures
// the host with and without the real-time rig. Measured on the 2-core CI virtual machine: at
// idle the latest wake-up of 20 s came 2 ms late; beside the safe-state rig, up to 33 ms late.
#pragma once

#include <pthread.h>
#include <sched.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <mutex>
#include <thread>
#include <vector>

#include "hasel/deploy/realtime.hpp"

namespace hasel::deploy {

class HostStallProbe {
 public:
  struct Stall {
    int cpu;
    int64_t from_ns, to_ns;  // CLOCK_REALTIME, as the rig's samples are stamped
  };

  /// Returns once every thread has tried its CPU and priority (realtime() is final then).
  explicit HostStallProbe(double threshold_s = 3e-3)
      : threshold_ns_(static_cast<int64_t>(threshold_s * 1e9)) {
    const std::vector<int> cpus = allowed_cpus();
    realtime_ = !cpus.empty();
    for (int cpu : cpus) threads_.emplace_back([this, cpu] { run(cpu); });
    std::unique_lock<std::mutex> lk(mu_);
    set_up_cv_.wait(lk, [&] { return set_up_ == cpus.size(); });
  }
  ~HostStallProbe() {
    stop_ = true;
    for (auto& t : threads_) t.join();
  }
  HostStallProbe(const HostStallProbe&) = delete;
  HostStallProbe& operator=(const HostStallProbe&) = delete;

  /// Every thread runs pinned at SCHED_FIFO 99 (false: not privileged; the stalls then say
  /// nothing about the host). Each stall is recorded once per CPU whose thread it held off.
  bool realtime() const { return realtime_; }
  std::vector<Stall> stalls() const {
    std::lock_guard<std::mutex> lk(mu_);
    return stalls_;
  }

 private:
  static int64_t ns(clockid_t c) {
    timespec t{};
    clock_gettime(c, &t);
    return static_cast<int64_t>(t.tv_sec) * 1'000'000'000 + t.tv_nsec;
  }
  void run(int cpu) {
    cpu_set_t set;
    CPU_ZERO(&set);
    CPU_SET(cpu, &set);
    sched_param sp{};
    sp.sched_priority = 99;
    if (pthread_setaffinity_np(pthread_self(), sizeof(set), &set) != 0 ||
        pthread_setschedparam(pthread_self(), SCHED_FIFO, &sp) != 0) {
      realtime_ = false;
    }
    {
      std::lock_guard<std::mutex> lk(mu_);
      ++set_up_;
    }
    set_up_cv_.notify_all();
    int64_t due = ns(CLOCK_MONOTONIC);
    while (!stop_) {
      due += 1'000'000;
      timespec t{};
      t.tv_sec = due / 1'000'000'000;
      t.tv_nsec = due % 1'000'000'000;
      clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &t, nullptr);
      const int64_t now_mono = ns(CLOCK_MONOTONIC);
      const int64_t late = now_mono - due;
      if (late > threshold_ns_) {
        const int64_t now = ns(CLOCK_REALTIME);
        std::lock_guard<std::mutex> lk(mu_);
        stalls_.push_back(Stall{cpu, now - late, now});
      }
      // Late by more than a period: the schedule starts again from now, so that one stall is
      // recorded once (catching up period by period would record it again at each).
      if (late > 1'000'000) due = now_mono;
    }
  }

  const int64_t threshold_ns_;
  std::atomic<bool> stop_{false};
  std::atomic<bool> realtime_{false};
  mutable std::mutex mu_;
  std::condition_variable set_up_cv_;
  size_t set_up_ = 0;  // threads that have tried their CPU and priority
  std::vector<Stall> stalls_;
  std::vector<std::thread> threads_;
};

}  // namespace hasel::deploy
