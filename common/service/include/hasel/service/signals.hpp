// Signals: SIGINT/SIGTERM -> stop, SIGUSR1 -> user flag (the amplifier's e-stop). Call
// Signals::install() FIRST in main (before any thread, Cyclone's included): it blocks the
// signals in every thread and handles them in one sigwait thread, which triggers the attached
// GuardConditions (never from a signal handler).
#pragma once

#include <atomic>
#include <mutex>
#include <thread>

#include "hasel/dds/dds.hpp"

namespace hasel::service {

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

}  // namespace hasel::service
