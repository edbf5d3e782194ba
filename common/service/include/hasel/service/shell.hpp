// Shell: what every service main needs around its node: the loopback participant, a WaitSet
// with the stop GuardCondition and the Heartbeat reader attached, the heartbeat publisher,
// inactivity timeouts and "the plant simulator has ended" detection, and the dispatch of the
// node's step (listeners or the main thread).
#pragma once

#include <atomic>
#include <chrono>
#include <exception>
#include <functional>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "hasel/dds/dds.hpp"
#include "hasel/service/args.hpp"
#include "hasel/service/clock.hpp"
#include "hasel/service/heartbeat.hpp"
#include "hasel/service/peer_monitor.hpp"
#include "hasel/service/run_config.hpp"
#include "hasel/service/run_main.hpp"
#include "hasel/service/signals.hpp"

namespace hasel::service {

class Shell {
 public:
  Shell(const Common& c, Signals& sig);
  ~Shell();
  dds::DomainParticipant& participant() { return pp_; }
  HeartbeatPublisher& heartbeat() { return *hb_; }
  PeerMonitor& peers() { return *peers_; }
  const Common& common() const { return c_; }
  Signals& signals() { return sig_; }

  /// Attaches a ReadCondition on `reader` to the WaitSet.
  template <typename T>
  void attach(const dds::DataReader<T>& reader) {
    conds_.push_back(std::make_unique<dds::ReadCondition>(reader));
    ws_.attach(*conds_.back());
  }

  /// Event-driven inputs. A reader given to listen() (instead of attach()) runs the service's
  /// processing step in its data-available listener, on the Cyclone thread that received the
  /// sample, from the moment dispatch() installs it: a hop then costs what ddsperf's does
  /// (bench_rig [1b]: 13 us one-way, against 35 us when a WaitSet thread has to be woken).
  /// The step runs under the shell's mutex, so the main thread, which still waits for the
  /// stop signal, heartbeats and timeouts, calls the same step (and reads the state it
  /// shares) under lock(). An exception from the step in a listener stops the listeners and
  /// is rethrown by the next wait() in the main thread.
  /// A listener never blocks on that mutex: one that finds the step busy leaves it pending,
  /// and whoever holds the mutex runs it again before letting go. That makes listeners safe
  /// in a container, where Cyclone delivers to a reader of the same process on the writer's
  /// thread: a lockstep tick's whole chain (AdcFrame -> sensor -> controller -> amplifier)
  /// runs on the plant's thread, and a listener re-entered on it (the sensor's VoltageCommand
  /// reader, inside the sensor's own write of the Measurement) defers to the step it is in.
  /// What Cyclone itself does not allow: a step in a listener writing on the writer whose
  /// delivery it is in (Cyclone holds that writer's lock), or reaching the reader whose listener
  /// it is in (one call per reader at a time); each hop of the loop writes another topic.
  template <typename T>
  void listen(dds::DataReader<T>& reader) {
    if (!c_.listener_dispatch) return attach(reader);
    listened_.push_back(
        {[&reader](std::function<void()> fn) { reader.on_data_available(std::move(fn)); },
         [&reader] { reader.remove_listener(); }});
  }
  /// Removes the listeners on destruction (declare it after every reader, writer and state the
  /// step uses, so it goes first when the scope unwinds).
  class Dispatch {
   public:
    explicit Dispatch(Shell* sh) : sh_(sh) {}
    Dispatch(Dispatch&& o) noexcept : sh_(o.sh_) { o.sh_ = nullptr; }
    Dispatch(const Dispatch&) = delete;
    Dispatch& operator=(const Dispatch&) = delete;
    ~Dispatch() {
      if (sh_) sh_->stop_dispatch();
    }

   private:
    Shell* sh_;
  };
  /// Installs `step` in the listeners of the listen()ed readers and runs it once (samples that
  /// came before).
  [[nodiscard]] Dispatch dispatch(std::function<void()> step);
  /// The main thread's call of the step (after a wait), under the mutex; rethrows a listener's
  /// failure instead of stepping again, and does nothing once the dispatch has stopped.
  void step();
  /// The mutex of the step, held: read what the step writes (do not call step() with it).
  /// Letting go runs a step a listener left pending meanwhile.
  /// (Not while an exception unwinds through it: a check that threw, such as a peer timeout,
  /// ends the loop, and no step should run after it.)
  class StepLock {
   public:
    explicit StepLock(Shell* sh) : sh_(sh), unwinding_(std::uncaught_exceptions()) {
      sh_->step_mu_.lock();
    }
    StepLock(const StepLock&) = delete;
    StepLock& operator=(const StepLock&) = delete;
    ~StepLock() {
      sh_->step_mu_.unlock();
      if (std::uncaught_exceptions() == unwinding_) sh_->run_pending();
    }

   private:
    Shell* sh_;
    int unwinding_;
  };
  [[nodiscard]] StepLock lock() { return StepLock(this); }
  /// Waits up to `timeout`; false when the service should end (signal; or, with
  /// `end_with_plant`, the plant simulator's heartbeat says STOPPING/FAILED or it is gone).
  bool wait(std::chrono::nanoseconds timeout);
  /// wait() until a period's deadline (monotonic ns). With the real-time option timer
  /// "clock_nanosleep" and no input on the main thread's WaitSet (listener dispatch, or no
  /// attached reader): an absolute clock_nanosleep to the deadline, then wait(0).
  bool wait_period(int64_t deadline_mono_ns);
  void set_running() { hb_->set_state(hasel_SERVICE_RUNNING); }
  /// Makes the main thread's wait() return now (from a listener, say: "the run is complete").
  void wake() { wake_.trigger(); }
  /// Lockstep inactivity: an input arrived now.
  void input_seen() {
    last_input_ = monotonic_ns();
    seen_input_ = true;
  }
  /// Throws PeerTimeout when no input came for peer_timeout_s (startup_timeout_s before the
  /// first one).
  void check_inactivity(const std::string& waiting_for) const;
  /// The service's exit status once its loop has ended and its summary is printed: 3 when the
  /// plant died (its heartbeat said FAILED, or it went without STOPPING), after a line
  /// "<instance>: peer plant_simulator-0 died (why)"; 0 otherwise.
  int finish() const;
  bool end_with_plant = true;
  std::string end_reason;
  /// When the run ended (CLOCK_REALTIME ns), once wait() returned false: the plant's own
  /// STOPPING time (its heartbeat's source time), or when the signal was seen.
  int64_t end_time_ns = 0;

 private:
  const Common& c_;
  Signals& sig_;
  dds::DomainParticipant pp_;
  std::unique_ptr<HeartbeatPublisher> hb_;
  std::unique_ptr<RunConfigPublisher> run_config_;
  std::unique_ptr<PeerMonitor> peers_;
  dds::WaitSet ws_;
  dds::GuardCondition stop_;
  dds::GuardCondition wake_;
  std::unique_ptr<dds::ReadCondition> hb_cond_;
  std::vector<std::unique_ptr<dds::ReadCondition>> conds_;
  std::string plant_;
  std::string peer_died_;  // why the plant's death ended the loop; "" if it did not
  int64_t last_input_ = 0, created_ = 0;
  bool seen_input_ = false;
  struct Listened {
    std::function<void(std::function<void()>)> install;
    std::function<void()> remove;
  };
  void stop_dispatch() noexcept;
  void step_locked_impl();  // under step_mu_
  /// Runs the step while one is pending and the mutex is free (try_lock: never blocks); a
  /// failure is kept for wait() as a listener's is.
  void run_pending() noexcept;
  void step_failed() noexcept;  // under step_mu_: keep the error, stop, wake the main thread
  std::vector<Listened> listened_;
  /// A mutex that knows its owner: try_lock() by the owning thread (a listener re-entered
  /// inside the step's own write) answers false instead of calling std::mutex::try_lock on a
  /// mutex the thread holds, which is undefined.
  class OwnedMutex {
   public:
    void lock() {
      mu_.lock();
      owner_.store(std::this_thread::get_id());
    }
    bool try_lock() {
      if (owner_.load() == std::this_thread::get_id()) return false;
      if (!mu_.try_lock()) return false;
      owner_.store(std::this_thread::get_id());
      return true;
    }
    void unlock() {
      owner_.store(std::thread::id());
      mu_.unlock();
    }

   private:
    std::mutex mu_;
    std::atomic<std::thread::id> owner_{};
  };
  OwnedMutex step_mu_;
  std::function<void()> step_;
  std::atomic<bool> pending_{false};  // a listener found the step busy: run it again
  bool dispatching_ = false;          // under step_mu_
  std::exception_ptr step_error_;     // under step_mu_
};

}  // namespace hasel::service
