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
// q_ref the Reference of the same sample time if it has arrived (else the latest earlier one)
// and v_cmd the latest VoltageCommand (after a burst the reader took at once, one of an
// earlier drain: the tap hands each reader's samples in turn). Sample time is simulation time
// in lockstep and CLOCK_REALTIME in real time: the decimation does not care which.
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
#include <functional>
#include <map>
#include <optional>
#include <vector>

#include "hasel/dds/topics.hpp"

namespace hasel::observe {

// TapSample::topic / LiveState::on_sample index of the Observation topic: one past the rig
// topics of dds::kAllTopics (it is derived from them and not one of them).
inline constexpr std::size_t kObservationTopic = std::size(dds::kAllTopics);

// Per actuator: joins Measurement with Reference and VoltageCommand into decimated points.
class TraceJoin {
 public:
  void on_reference(const msg::Reference& r);
  void on_voltage_command(const msg::VoltageCommand& c);
  // The point of this Measurement when it is at least `decimation_ns` of sample time after the
  // previous point (or the first), else nullopt.
  std::optional<msg::ObservedPoint> on_measurement(const msg::Measurement& m,
                                                   int64_t decimation_ns);

 private:
  std::map<int64_t, double> recent_refs_;  // sample_time_ns -> q_ref_m (the last 2048)
  double last_ref_m_ = 0, last_cmd_V_ = 0;
  int64_t last_point_t_ns_ = 0;
  bool have_point_ = false;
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
  // Calls `emit` for each Observation due at wall time `now_ns` (see above); `all` emits
  // everything pending regardless of the rate (at the end of a run).
  void take_due(int64_t now_ns, const std::function<void(const msg::Observation&)>& emit,
                bool all = false);

  uint64_t points_dropped() const { return dropped_; }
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
