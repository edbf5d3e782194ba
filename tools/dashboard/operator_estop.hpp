// The operator's e-stop on hasel/sys/estop, shared by `hasel estop` and the dashboard's button
// (`hasel dashboard --estop`).
//
// One participant with an EStop writer (the estop QoS profile: reliable, transient-local,
// keyed by source) and an AmplifierStatus reader (the status profile: the newest status per
// actuator). A latched sample halts one actuator or all (hasel_ALL_ACTUATORS); the amplifier
// ramps its output to 0 V and holds it there until its process restarts. While the writer
// lives its samples stay on the topic: an amplifier that starts meanwhile comes up stopped. A
// sample with latched = false (`hasel estop --release`) is recorded but re-arms nothing: the
// amplifier ignores releases, and the writer's history still holds the stop for a late joiner.
//
// Acknowledgement alone does not show that an amplifier stopped: the recorder reads EStop too.
// confirm_stopped() waits for the amplifiers' own AmplifierStatus saying ESTOP.
//
// Under DDS Security the participant must use the identity `operator` of `hasel security
// init` (operator_security()): it and the controller are the only identities allowed to write
// EStop; any other identity's writer is refused by its own access control.
#pragma once

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "hasel/dds/dds.hpp"
#include "hasel/dds/security.hpp"

namespace hasel::dashboard {

inline constexpr const char* kOperatorIdentity = "operator";
// The security files of identity `operator` in `dir` (a `hasel security init` folder), else
// from $HASEL_SECURITY_IDENTITY_DIR (an identity folder, first) or $HASEL_SECURITY_DIR when
// `dir` is empty; nullopt when none is set (an open domain). Throws naming a missing file.
std::optional<dds::SecurityFiles> operator_security(const std::string& dir);

// `prefix`-<$USER> (else the name of the process's user id, else "unknown"): the EStop source
// of a person's tool.
std::string user_source(const std::string& prefix);

// The largest actuator id an EStop can address one by one (hasel_ALL_ACTUATORS is "all").
inline constexpr long kMaxActuatorId = static_cast<long>(hasel_ALL_ACTUATORS) - 1;

struct OperatorEStopOptions {
  int domain = 42;
  std::string tag;
  std::optional<dds::SecurityFiles> security;  // identity operator's files; nullopt = open
  std::string extra_config_xml;                // appended to the Cyclone configuration
  std::string source;                          // the EStop key; "" = user_source("operator")
};

struct EStopResult {
  std::string source;
  long actuator = -1;  // -1: all actuators
  bool latched = true;
  uint32_t matched = 0;       // EStop readers (amplifiers, recorder) matched after the write
  bool acknowledged = false;  // written, and every matched reader (at least one) acknowledged it
  std::string error;          // why not acknowledged ("" when it was)
};

struct StopConfirmation {
  // Every addressed amplifier (at least one) reports ESTOP; for all actuators also: every
  // matched AmplifierStatus writer (amplifier process) has been heard from.
  bool confirmed = false;
  std::map<uint32_t, msg::AmplifierStatus> amplifiers;  // addressed, newest status each
  std::vector<uint32_t> not_stopped;  // addressed and not reporting ESTOP (or no status)
  uint32_t unheard_writers = 0;       // matched status writers with no status yet
};

class OperatorEStop {
 public:
  // Joins the domain (the same configuration as make_rig_participant: CYCLONEDDS_URI when set,
  // else loopback only). Throws naming the domain on failure, and NOT_ALLOWED_BY_SECURITY
  // when the identity may not write EStop.
  explicit OperatorEStop(const OperatorEStopOptions& options);

  const std::string& source() const { return source_; }
  uint32_t readers() const;  // EStop readers matched now (amplifiers and the recorder)
  bool wait_for_readers(uint32_t count, std::chrono::milliseconds timeout) const;
  // Waits until some amplifier's status has arrived (an amplifier is running) and every
  // matched AmplifierStatus writer has been heard from; false when none is heard within the
  // timeout (the writers matched late are then left to confirm_stopped).
  bool wait_for_amplifier(std::chrono::milliseconds timeout);

  // Writes one EStop sample (stop when `latched`, else release) for actuator `actuator`
  // (-1: all; else 0..kMaxActuatorId, std::invalid_argument otherwise) and waits up to
  // `ack_timeout` for every matched reader to acknowledge it. Only the write is serialised: a
  // stop is never held up by another call's wait.
  EStopResult send(long actuator, bool latched, const std::string& reason,
                   std::chrono::milliseconds ack_timeout);

  // Waits up to `timeout` until the addressed amplifiers report ESTOP: actuator `actuator`'s,
  // or for -1 every amplifier with a live status instance (at least one), from every matched
  // AmplifierStatus writer. A status is the amplifier's own: ESTOP is latched until it
  // restarts, so an ESTOP from an earlier stop is still true.
  StopConfirmation confirm_stopped(long actuator, std::chrono::milliseconds timeout);

  // The newest AmplifierStatus of each actuator whose amplifier is still there (its status
  // instance alive: a dead amplifier's is dropped once Cyclone reports it without writer);
  // takes what has arrived.
  std::map<uint32_t, msg::AmplifierStatus> amplifier_status();

 private:
  std::string source_;
  dds::DomainParticipant participant_;
  dds::Topic<msg::EStop> estop_topic_;
  dds::DataWriter<msg::EStop> estop_writer_;
  dds::Topic<msg::AmplifierStatus> status_topic_;
  dds::DataReader<msg::AmplifierStatus> status_reader_;
  std::mutex write_mutex_;  // one write at a time: seq_ in order
  uint64_t seq_ = 0;
  std::mutex status_mutex_;
  std::map<uint32_t, msg::AmplifierStatus> status_;
  std::map<uint32_t, dds_instance_handle_t> status_writer_;  // who wrote each actuator's
  uint32_t unheard_writers();  // matched status writers that no kept status came from
};

}  // namespace hasel::dashboard
