#include "hasel/service/shell.hpp"

#include <algorithm>
#include <cerrno>
#include <cstdlib>
#include <ctime>
#include <iostream>
#include <utility>

#include "hasel/dds/security.hpp"

namespace hasel::service {

namespace {
/// "signal N", or "stop requested" (a container stopping its components).
std::string stop_reason(const Signals& sig) {
  const int n = sig.last_signal();
  return n == 0 ? "stop requested" : "signal " + std::to_string(n);
}

// HASEL_SECURITY_DIR set: DDS Security with the identity of the service's kind.
dds::DomainParticipant make_pp(const Common& c) {
  return dds::make_rig_participant(static_cast<dds_domainid_t>(c.domain), c.tag,
                                   dds::security_from_env(c.kind));
}
}  // namespace

Shell::Shell(const Common& c, Signals& sig)
    : c_(c),
      sig_(sig),
      pp_(make_pp(c)),
      hb_(std::make_unique<HeartbeatPublisher>(pp_, c.instance)),
      run_config_(std::make_unique<RunConfigPublisher>(pp_, c.instance, c.tag, c.root.raw())),
      peers_(std::make_unique<PeerMonitor>(pp_)),
      ws_(pp_),
      stop_(pp_),
      wake_(pp_),
      plant_(instance_name("plant_simulator",
                           actuators_of(c.root, "plant_simulator", c.cli_actuator))),
      created_(monotonic_ns()) {
  hb_cond_ = std::make_unique<dds::ReadCondition>(peers_->reader());
  ws_.attach(*hb_cond_);
  ws_.attach(stop_);
  ws_.attach(wake_);
  sig_.attach(&stop_);
  if (sig_.stop_requested()) stop_.trigger();
}

Shell::~Shell() {
  sig_.detach();
  if (hb_) {
    hb_->set_state(hasel_SERVICE_STOPPING);
    hb_->stop();
  }
}

Shell::Dispatch Shell::dispatch(std::function<void()> fn) {
  Dispatch guard(this);  // first: a throw below (an install, the first step) removes the listeners
  {
    std::lock_guard<OwnedMutex> lk(step_mu_);
    step_ = std::move(fn);
    dispatching_ = true;
  }
  for (auto& l : listened_) {
    l.install([this] {
      pending_.store(true);
      run_pending();
    });
  }
  step();
  return guard;
}

void Shell::step() {
  {
    std::lock_guard<OwnedMutex> lk(step_mu_);
    step_locked_impl();
  }
  run_pending();
}

void Shell::step_locked_impl() {
  // A listener's step failed: its error, not another step on half-updated state.
  if (step_error_) std::rethrow_exception(std::exchange(step_error_, nullptr));
  if (dispatching_) step_();
}

void Shell::step_failed() noexcept {
  step_error_ = std::current_exception();
  dispatching_ = false;
  try {
    wake_.trigger();  // the main thread's wait() rethrows
  } catch (...) {
    // Cyclone refused (entity gone): the next wait() still finds the error
  }
}

void Shell::run_pending() noexcept {
  // Whoever holds the mutex runs what was left pending before it lets go: a listener that
  // sets pending_ after the holder's last look finds the mutex free here and runs it itself.
  while (pending_.load()) {
    std::unique_lock<OwnedMutex> lk(step_mu_, std::try_to_lock);
    if (!lk.owns_lock()) return;  // the holder looks again after it lets go
    while (pending_.exchange(false)) {
      if (!dispatching_ || step_error_) continue;
      try {
        step_();
      } catch (...) {
        step_failed();
      }
    }
  }
}

void Shell::stop_dispatch() noexcept {
  {
    std::lock_guard<OwnedMutex> lk(step_mu_);
    dispatching_ = false;
  }
  for (auto& l : listened_) l.remove();  // returns once no listener call is running
}

bool Shell::wait(std::chrono::nanoseconds timeout) {
  {
    std::lock_guard<OwnedMutex> lk(step_mu_);
    if (step_error_) std::rethrow_exception(std::exchange(step_error_, nullptr));
  }
  // A listener that found the mutex held just now left its step pending: run it rather than
  // sleep on it (listened readers are not on the WaitSet).
  run_pending();
  if (sig_.stop_requested()) {
    end_reason = stop_reason(sig_);
    end_time_ns = realtime_ns();
    return false;
  }
  ws_.wait(timeout);
  if (wake_.triggered()) wake_.reset_trigger();
  {
    std::lock_guard<OwnedMutex> lk(step_mu_);
    if (step_error_) std::rethrow_exception(std::exchange(step_error_, nullptr));
  }
  run_pending();
  if (sig_.stop_requested()) {
    end_reason = stop_reason(sig_);
    end_time_ns = realtime_ns();
    return false;
  }
  peers_->poll();
  if (end_with_plant && peers_->ended(plant_)) {
    if (const std::string why = peers_->died(plant_); !why.empty()) {
      // The loop ends as on any other end, so the service still prints its summary (what it
      // measured, what DDS Security refused); finish() then says so and exits 3.
      peer_died_ = "peer " + plant_ + " died (" + why + ")";
      end_reason = "peer " + plant_ + " died";
      end_time_ns = realtime_ns();
      return false;
    }
    end_reason = "plant simulator ended";
    end_time_ns = peers_->ended_at_ns(plant_);
    if (end_time_ns == 0) end_time_ns = realtime_ns();
    return false;
  }
  return true;
}

int Shell::finish() const {
  if (peer_died_.empty()) return 0;
  std::cerr << (c_.instance + ": " + peer_died_ + "\n") << std::flush;
  return 3;
}

bool Shell::wait_period(int64_t deadline_mono_ns) {
  const int64_t now = monotonic_ns();
  if (c_.realtime.timer != deploy::TimerKind::kClockNanosleep ||
      (!conds_.empty() && !c_.listener_dispatch) || deadline_mono_ns <= now) {
    return wait(std::chrono::nanoseconds(std::max<int64_t>(0, deadline_mono_ns - now)));
  }
  // The period's deadline by an absolute sleep (no drift from a late wake-up; nothing of the
  // inputs waits on the main thread), then the WaitSet's conditions polled: the stop signal,
  // the heartbeats.
  const timespec ts{static_cast<time_t>(deadline_mono_ns / 1000000000),
                    static_cast<long>(deadline_mono_ns % 1000000000)};
  while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr) == EINTR) {
    if (sig_.stop_requested()) break;
  }
  return wait(std::chrono::nanoseconds(0));
}

void Shell::check_inactivity(const std::string& waiting_for) const {
  const int64_t now = monotonic_ns();
  if (!seen_input_) {
    if (now - created_ > static_cast<int64_t>(c_.startup_timeout_s * 1e9)) {
      throw PeerTimeout(c_.instance + ": no " + waiting_for + " within startup_timeout_s = " +
                        std::to_string(c_.startup_timeout_s) + " s");
    }
  } else if (now - last_input_ > static_cast<int64_t>(c_.peer_timeout_s * 1e9)) {
    throw PeerTimeout(c_.instance + ": no " + waiting_for + " for peer_timeout_s = " +
                      std::to_string(c_.peer_timeout_s) + " s (peer dead?)");
  }
}

}  // namespace hasel::service
