// Signals: SIGINT/SIGTERM -> stop, SIGUSR1 -> user flag (the amplifier's e-stop). Call
// Signals::install() FIRST in main (before any thread, Cyclone's included): it blocks the
// signals in every thread and handles them in one sigwait thread, which triggers the attached
// GuardConditions (never from a signal handler).
//
// Components (hasel container: several services in one process): each gets its own
// Signals from component(), which sees every process signal as the process's Signals does
// (stop, SIGUSR1) and can also be stopped alone (request_stop: the container stops the other
// components when one fails), with its own GuardCondition and its own SIGUSR1 flag.
#pragma once

#include <atomic>
#include <memory>
#include <mutex>
#include <thread>
#include <vector>

#include "hasel/dds/dds.hpp"

namespace hasel::service {

class Signals {
 public:
  static Signals& install();
  ~Signals();
  Signals(const Signals&) = delete;
  Signals& operator=(const Signals&) = delete;
  /// A component's Signals, fed by this one (install()'s) until it is destroyed.
  std::unique_ptr<Signals> component();
  void attach(dds::GuardCondition* wake);  ///< triggered on every signal
  void detach();
  bool stop_requested() const { return stop_.load(); }
  bool take_usr1() { return usr1_.exchange(false); }
  /// The signal that stopped it (0: request_stop() without a signal).
  int last_signal() const { return last_.load(); }
  /// A component's (hasel container), not the process's.
  bool is_component() const { return parent_ != nullptr; }
  /// Stops this one and its components (not its parent).
  void request_stop();

 private:
  struct ComponentTag {};
  Signals();
  Signals(ComponentTag, Signals* parent);
  void run();
  void deliver(int sig);  ///< as the sigwait thread saw `sig`
  void trigger_locked();  ///< under mu_
  std::atomic<bool> stop_{false}, usr1_{false};
  std::atomic<int> last_{0};
  std::mutex mu_;
  dds::GuardCondition* wake_ = nullptr;  // under mu_
  std::vector<Signals*> components_;     // under mu_
  Signals* parent_ = nullptr;
  std::thread thread_;
};

}  // namespace hasel::service
