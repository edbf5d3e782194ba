// Heartbeat: a thread publishing Heartbeat{service, state, pid, uptime, run_start} at `rate_Hz`,
// and at once on every state change.
#pragma once

#include <atomic>
#include <cstdint>
#include <mutex>
#include <string>
#include <thread>

#include "hasel/dds/dds.hpp"

namespace hasel::service {

class HeartbeatPublisher {
 public:
  HeartbeatPublisher(const dds::DomainParticipant& pp, std::string instance, double rate_Hz = 5);
  ~HeartbeatPublisher();
  void set_state(hasel_ServiceState s);
  hasel_ServiceState state() const { return state_.load(); }
  /// CLOCK_REALTIME of the run's t = 0 (the clock master sets it before RUNNING; 0: none), so a
  /// service that (re)starts mid-run can resume at the run's present time.
  void set_run_start(int64_t realtime_ns) { run_start_ns_ = realtime_ns; }
  void stop();

 private:
  void publish();
  dds::Topic<msg::Heartbeat> topic_;
  dds::DataWriter<msg::Heartbeat> writer_;
  std::string instance_;
  std::atomic<hasel_ServiceState> state_{hasel_SERVICE_STARTING};
  std::atomic<bool> quit_{false};
  std::atomic<int64_t> run_start_ns_{0};
  std::mutex mu_;
  uint64_t seq_ = 0;
  int64_t t0_;
  std::thread thread_;
  double rate_Hz_;
};

}  // namespace hasel::service
