#include "hasel/service/heartbeat.hpp"

#include <unistd.h>

#include <chrono>
#include <iostream>

#include "hasel/service/clock.hpp"
#include "hasel/service/log_line.hpp"

namespace hasel::service {

HeartbeatPublisher::HeartbeatPublisher(const dds::DomainParticipant& pp, std::string instance,
                                       double rate_Hz)
    : topic_(pp),
      writer_(pp, topic_),
      instance_(std::move(instance)),
      t0_(monotonic_ns()),
      rate_Hz_(rate_Hz) {
  publish();
  thread_ = std::thread([this] {
    const auto dt = std::chrono::nanoseconds(static_cast<int64_t>(1e9 / rate_Hz_));
    auto next = std::chrono::steady_clock::now();
    while (!quit_) {
      next += dt;
      while (!quit_ && std::chrono::steady_clock::now() < next) {
        std::this_thread::sleep_for(std::chrono::milliseconds(10));
      }
      if (!quit_) publish();
    }
  });
}

HeartbeatPublisher::~HeartbeatPublisher() { stop(); }

void HeartbeatPublisher::stop() {
  quit_ = true;
  if (thread_.joinable()) thread_.join();
}

void HeartbeatPublisher::set_state(hasel_ServiceState s) {
  if (state_.exchange(s) != s) publish();
}

void HeartbeatPublisher::publish() {
  std::lock_guard<std::mutex> lk(mu_);
  msg::Heartbeat hb{};
  hb.seq = seq_++;
  hb.sample_time_ns = realtime_ns();
  hb.source_time_ns = hb.sample_time_ns;
  dds::set_string_truncated(hb.service, instance_);
  hb.state = state_.load();
  hb.pid = static_cast<int32_t>(getpid());
  hb.uptime_ns = monotonic_ns() - t0_;
  hb.run_start_ns = run_start_ns_.load();
  try {
    writer_.write(hb);
  } catch (const std::exception& e) {
    service::LogLine() << instance_ << ": heartbeat: " << e.what();
  }
}

}  // namespace hasel::service
