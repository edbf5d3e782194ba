#include "operator_estop.hpp"

#include <dds/dds.h>
#include <pwd.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <set>
#include <stdexcept>
#include <thread>

namespace hasel::dashboard {

namespace {

using Clock = std::chrono::steady_clock;

int64_t realtime_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

}  // namespace

std::string user_source(const std::string& prefix) {
  if (const char* u = std::getenv("USER"); u != nullptr && *u != '\0') return prefix + "-" + u;
  if (const passwd* pw = getpwuid(getuid()); pw != nullptr && pw->pw_name != nullptr)
    return prefix + "-" + pw->pw_name;
  return prefix + "-unknown";
}

std::optional<dds::SecurityFiles> operator_security(const std::string& dir) {
  if (!dir.empty()) return dds::security_files(dir, kOperatorIdentity);
  return dds::security_from_env(kOperatorIdentity);
}

OperatorEStop::OperatorEStop(const OperatorEStopOptions& o)
    : source_(o.source.empty() ? user_source("operator") : o.source),
      participant_(dds::make_rig_participant(static_cast<dds_domainid_t>(o.domain), o.tag,
                                             o.security, o.extra_config_xml)),
      estop_topic_(participant_),
      estop_writer_(participant_, estop_topic_),
      status_topic_(participant_),
      status_reader_(participant_, status_topic_) {}

uint32_t OperatorEStop::readers() const { return estop_writer_.matched_readers(); }

bool OperatorEStop::wait_for_readers(uint32_t count, std::chrono::milliseconds timeout) const {
  return estop_writer_.wait_for_readers(count, timeout);
}

bool OperatorEStop::wait_for_amplifier(std::chrono::milliseconds timeout) {
  const auto end = Clock::now() + timeout;
  for (;;) {
    const bool heard = !amplifier_status().empty();
    if (heard && unheard_writers() == 0) return true;
    if (Clock::now() >= end) return heard;
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
}

uint32_t OperatorEStop::unheard_writers() {
  const std::lock_guard<std::mutex> lock(status_mutex_);
  std::set<dds_instance_handle_t> heard;
  for (const auto& [id, w] : status_writer_) heard.insert(w);
  const uint32_t matched = status_reader_.matched_writers();
  return matched > heard.size() ? matched - static_cast<uint32_t>(heard.size()) : 0;
}

EStopResult OperatorEStop::send(long actuator, bool latched, const std::string& reason,
                                std::chrono::milliseconds ack_timeout) {
  if (actuator < -1 || actuator > kMaxActuatorId)
    throw std::invalid_argument("e-stop: actuator " + std::to_string(actuator) + " outside 0.." +
                                std::to_string(kMaxActuatorId) + " (-1: all)");
  EStopResult r;
  r.source = source_;
  r.actuator = actuator;
  r.latched = latched;
  msg::EStop e{};
  e.sample_time_ns = e.source_time_ns = realtime_ns();
  dds::set_string_truncated(e.source, source_);
  e.actuator_id = actuator < 0 ? hasel_ALL_ACTUATORS : static_cast<uint32_t>(actuator);
  e.latched = latched;
  dds::set_string_truncated(e.reason, reason);
  {
    const std::lock_guard<std::mutex> lock(write_mutex_);
    e.seq = seq_++;
    estop_writer_.write(e);
  }
  // Outside the lock: another call (a stop after a slow release) writes at once.
  const dds_return_t rc = dds_wait_for_acks(estop_writer_.handle(), DDS_MSECS(ack_timeout.count()));
  r.matched = estop_writer_.matched_readers();
  r.acknowledged = rc == DDS_RETCODE_OK && r.matched > 0;
  if (rc != DDS_RETCODE_OK)
    r.error = "not acknowledged by every EStop reader within " +
              std::to_string(ack_timeout.count()) + " ms (" + dds_strretcode(rc) + ")";
  else if (r.matched == 0)
    r.error = "no EStop reader is matched";
  return r;
}

StopConfirmation OperatorEStop::confirm_stopped(long actuator, std::chrono::milliseconds timeout) {
  const auto end = Clock::now() + timeout;
  for (;;) {
    StopConfirmation c;
    const auto heard = amplifier_status();
    if (actuator >= 0) {
      const auto id = static_cast<uint32_t>(actuator);
      if (const auto it = heard.find(id); it != heard.end()) c.amplifiers.insert(*it);
      if (c.amplifiers.empty()) c.not_stopped.push_back(id);
    } else {
      c.amplifiers = heard;
    }
    for (const auto& [id, s] : c.amplifiers)
      if (s.state != hasel_AMPLIFIER_ESTOP) c.not_stopped.push_back(id);
    if (actuator < 0) c.unheard_writers = unheard_writers();
    c.confirmed = !c.amplifiers.empty() && c.not_stopped.empty() && c.unheard_writers == 0;
    if (c.confirmed || Clock::now() >= end) return c;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
}

std::map<uint32_t, msg::AmplifierStatus> OperatorEStop::amplifier_status() {
  const std::lock_guard<std::mutex> lock(status_mutex_);
  for (const auto& s : status_reader_.take_with_info()) {
    if (s.info.valid_data && s.info.instance_state == dds::InstanceState::kAlive) {
      status_[s.data.actuator_id] = s.data;
      status_writer_[s.data.actuator_id] = s.info.publication_handle;
    } else if (s.info.instance_state != dds::InstanceState::kAlive) {
      status_.erase(s.data.actuator_id);  // its amplifier is gone (no writer, or disposed)
      status_writer_.erase(s.data.actuator_id);
    }
  }
  return status_;
}

}  // namespace hasel::dashboard
