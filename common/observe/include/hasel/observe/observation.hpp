// The decimated observation of the loop (topic hasel/observe/actuator, type Observation in
// idl/hasel.idl), built from the rig's own samples by a process that reads all of them (the
// recorder), so that observers such as the dashboard subscribe to ~40 messages per second and
// actuator instead of every 1 kHz stream. Pure: no DDS, no clock read (the caller passes the
// wall time).
//
// Why: every sample of a 1 kHz topic is one UDP datagram per writer to every matched reader's
// participant, and that participant's receive thread wakes for each. A dashboard subscribed to
// Reference, Measurement, VoltageCommand and ControllerStatus took ~4000 datagrams per second
// and actuator, two thirds of its CPU in the kernel; Cyclone 0.10 has no time-based filter to
// thin them at the writer. One process already receives them all, and one Observation per
// 25 ms carries what the page shows.
//
// Trace points (TraceJoin): one per `decimation_s` of sample time, driven by Measurement:
// (t, q_ref, q, v_cmd, v_monitor, i) where t and (q, v_monitor, i) are the Measurement's,
// q_ref the Reference of the same sample time (else the latest earlier one) and v_cmd the
// VoltageCommand of the same sample time, the one the controller computed from that
// Measurement (else the latest earlier one). A point waits for both: it goes out once a
// VoltageCommand and a Reference of its sample time or later have arrived (they come from
// different writers, so either may reach this reader after the other), or once it has waited
// kMaxWait of wall time (a late or missing one: a reader that wakes for every sample drains
// far more often than the other writers' samples can be late, so the wait is timed, not
// counted in drains). The reader hands each topic's
// samples in turn, so after a burst all the Measurements come before all the commands: joining
// "the latest command" at the Measurement gave every point of the burst the last command of the
// previous drain. Sample time is simulation time in lockstep and CLOCK_REALTIME in real time:
// the decimation does not care which.
//
// An Observation of an actuator goes out 1/rate_hz of wall time after its previous one when
// there is something new, or at once when OBSERVATION_POINTS points wait; each carries the
// points made since the previous one (in order) and the latest Reference, Measurement,
// VoltageCommand, ControllerStatus and AmplifierStatus exactly as received (bit in `present`).
// Points beyond max_pending (a publisher that cannot keep up) are dropped oldest first and
// counted.
#pragma once

#include <cstddef>
#include <cstdint>
#include <deque>
#include <functional>
#include <map>
#include <optional>
#include <vector>

#include "hasel/dds/topics.hpp"

namespace hasel::observe {

// TapSample::topic / LiveState::on_sample index of the Observation topic: its index in
// dds::kPublishedTopics, one past the rig topics of dds::kAllTopics (it is derived from them
// and not one of them).
inline constexpr std::size_t kObservationTopic = std::size(dds::kAllTopics);
static_assert(dds::kPublishedTopics[kObservationTopic].name == dds::topic_names::kObservation);

// Per actuator: joins Measurement with Reference and VoltageCommand into decimated points.
class TraceJoin {
 public:
  using Emit = std::function<void(const msg::ObservedPoint&)>;

  void on_reference(const msg::Reference& r);
  void on_voltage_command(const msg::VoltageCommand& c);
  // Starts the point of this Measurement when it is at least `decimation_ns` of sample time
  // after the previous point (or the first); true if it did. The point waits for its command
  // and reference.
  bool on_measurement(const msg::Measurement& m, int64_t decimation_ns);
  // Emits, in order, the waiting points whose command and reference have arrived (a
  // VoltageCommand and a Reference of their sample time or later).
  void take_ready(const Emit& emit);
  // The end of one drain of the readers at wall time `now_ns`: take_ready, then the points
  // that have waited kMaxWait since the first end_drain that saw them (joined with the latest
  // earlier reference and command). With `all`, every waiting point goes.
  void end_drain(const Emit& emit, int64_t now_ns, bool all = false);
  std::size_t waiting() const { return waiting_.size(); }
  // Points dropped because more than kMaxWaiting waited (end_drain never called).
  uint64_t dropped() const { return dropped_; }

  static constexpr std::size_t kMaxWaiting = 4096;
  static constexpr int64_t kMaxWaitNs = 100'000'000;  // kMaxWait: 0.1 s

 private:
  struct Waiting {
    msg::ObservedPoint point;
    int64_t since_ns = -1;  // wall time of the first end_drain that saw it (-1: none yet)
  };
  msg::ObservedPoint joined(msg::ObservedPoint p) const;

  std::map<int64_t, double> recent_refs_;  // sample_time_ns -> q_ref_m (the last 2048)
  std::map<int64_t, double> recent_cmds_;  // sample_time_ns -> v_cmd_V (the last 2048)
  std::deque<Waiting> waiting_;
  double last_ref_m_ = 0;
  int64_t last_ref_t_ns_ = 0;
  bool have_ref_ = false;
  int64_t last_cmd_t_ns_ = 0;
  bool have_cmd_ = false;
  int64_t last_point_t_ns_ = 0;
  bool have_point_ = false;
  uint64_t dropped_ = 0;
};

struct ObservationConfig {
  double decimation_s = 0.005;     // one trace point per 5 ms of sample time
  double rate_hz = 40;             // Observations per second and actuator (wall time)
  std::size_t max_pending = 4096;  // points kept per actuator while waiting to go out
};

class ObservationBuilder {
 public:
  explicit ObservationBuilder(ObservationConfig config = {});

  // One sample of rig topic `topic` (index in dds::kAllTopics); false (ignored) for a topic
  // the Observation does not carry.
  bool on_sample(std::size_t topic, const void* sample);
  // The end of one drain of the readers (call it after each; it ends the drain of every
  // actuator's TraceJoin): calls `emit` for each Observation due at wall time `now_ns` (see
  // above); `all` emits everything pending regardless of the rate (at the end of a run).
  void take_due(int64_t now_ns, const std::function<void(const msg::Observation&)>& emit,
                bool all = false);

  uint64_t points_dropped() const;
  const ObservationConfig& config() const { return config_; }

 private:
  struct Actuator {
    TraceJoin join;
    std::vector<msg::ObservedPoint> pending;
    msg::Observation latest{};  // seq, present and the latest samples; points unused
    bool fresh = false;         // something arrived since the last Observation
    int64_t last_emit_ns = 0;
    bool emitted = false;
  };

  ObservationConfig config_;
  int64_t decimation_ns_ = 0;
  int64_t period_ns_ = 0;
  std::map<uint32_t, Actuator> actuators_;
  uint64_t dropped_ = 0;
};

}  // namespace hasel::observe
