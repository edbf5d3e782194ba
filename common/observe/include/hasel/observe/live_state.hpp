// What the live dashboard shows, kept from the samples a read-only tap delivers. Pure: no DDS,
// no clock read inside (the caller passes wall time), thread-safe (one mutex).
//
// Fed either by the Observation topic (topic index kObservationTopic, observation.hpp: the
// recorder's decimated view, what `hasel dashboard` reads by default) or by the rig topics
// themselves (Reference, Measurement, VoltageCommand, the status topics). Either way, per
// actuator a trace of decimated points, one per `decimation_s` of sample time:
// (t, q_ref, q, v_cmd, v_monitor, i, e = q_ref - q), joined as observe::TraceJoin does (from
// the rig topics here, or by the Observation's publisher): q_ref and v_cmd are the Reference
// and VoltageCommand of the point's sample time, so a point from the rig topics appears when
// both have arrived (or 0.1 s later, end_drain()). The trace is a ring of `capacity`
// points, so memory stays bounded in a long real-time run. Sample time is simulation time in
// lockstep and CLOCK_REALTIME in real time: the decimation and the plots do not care which.
//
// Also the latest sample of every per-actuator topic (kept as bytes, turned into JSON only
// when an update is built; from an Observation, the samples it carries), each service's last
// Heartbeat and how long ago it came, the controller's deadline misses and the amplifier's
// watchdog trips (from their status), the sequence gaps this observer saw in what it reads
// (recording::LossCounter), and the recorder's losses when the caller reads them from the
// recording (set_recorder_losses).
#pragma once

#include <cstddef>
#include <cstdint>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "hasel/observe/observation.hpp"
#include "hasel/recording/loss.hpp"

namespace hasel::observe {

struct LiveConfig {
  double decimation_s = 0.005;  // one trace point per 5 ms of sample time (200 /s of it)
  std::size_t capacity = 6000;  // points kept per actuator (30 s at the default decimation)
  double stale_after_s = 3.0;   // a service whose heartbeat is older is shown as stale
};

struct TracePoint {
  int64_t t_ns = 0;
  double q_ref_m = 0, q_m = 0, v_cmd_V = 0, v_monitor_V = 0, i_A = 0, e_m = 0;
};

class LiveState {
 public:
  explicit LiveState(LiveConfig config = {});

  // One sample of rig topic `topic` (index in dds::kAllTopics, or kObservationTopic for an
  // Observation); `writer` identifies its writer (loss accounting); `wall_ns` is when it
  // arrived.
  void on_sample(std::size_t topic, const void* sample, int64_t writer, int64_t wall_ns);
  // After each drain of the tap (at wall time `wall_ns`): the rig topics' trace points still
  // waiting for their VoltageCommand or Reference go out once they have waited 0.1 s
  // (TraceJoin::end_drain). No effect on the points of Observations (their publisher joined
  // them).
  void end_drain(int64_t wall_ns);
  void set_recorder_losses(const std::vector<recording::StreamStats>& streams,
                           const std::string& source);

  // What a client has been sent: the next trace point index per actuator.
  struct Cursor {
    std::map<uint32_t, uint64_t> next;
    uint64_t updates = 0;
  };
  // The update for one client: the trace points it has not had yet (all kept ones on the
  // first call), the latest samples, services, counters. Advances `cursor`.
  nlohmann::json update(Cursor& cursor, int64_t wall_ns) const;

  std::vector<TracePoint> trace(uint32_t actuator) const;  // kept points, oldest first
  uint64_t samples() const;

 private:
  struct Latest {
    std::vector<unsigned char> bytes;
    int64_t wall_ns = 0;
  };
  struct Actuator {
    std::vector<TracePoint> ring;  // capacity_ slots, written at (index % capacity)
    uint64_t points = 0;           // trace points ever made
    int64_t last_point_t_ns = 0;
    bool have_point = false;
    TraceJoin join;                        // fed by the rig topics
    std::map<std::size_t, Latest> latest;  // topic index -> last sample
  };
  struct Service {
    std::vector<unsigned char> bytes;  // last Heartbeat
    int64_t wall_ns = 0;
    uint64_t beats = 0;
  };

  void add_point(Actuator& a, const msg::ObservedPoint& p);
  void on_observation(const msg::Observation& o, int64_t writer, int64_t wall_ns);

  LiveConfig config_;
  mutable std::mutex mutex_;
  std::map<uint32_t, Actuator> actuators_;
  std::map<std::string, Service> services_;
  std::vector<recording::StreamStats> recorder_losses_;
  std::string recorder_source_;
  recording::LossCounter own_losses_;
  uint64_t samples_ = 0;
};

}  // namespace hasel::observe
