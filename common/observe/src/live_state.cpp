#include "hasel/observe/live_state.hpp"

#include <algorithm>
#include <cstring>
#include <stdexcept>

#include "hasel/dds/strings.hpp"
#include "hasel/dds/topics.hpp"
#include "hasel/observe/sample_json.hpp"
#include "hasel/recording/rig_topics.hpp"

namespace hasel::observe {

using nlohmann::json;

namespace {

constexpr std::size_t kMeasurement = dds::topic_index<msg::Measurement>();
constexpr std::size_t kReference = dds::topic_index<msg::Reference>();
constexpr std::size_t kVoltageCommand = dds::topic_index<msg::VoltageCommand>();
constexpr std::size_t kControllerStatus = dds::topic_index<msg::ControllerStatus>();
constexpr std::size_t kAmplifierStatus = dds::topic_index<msg::AmplifierStatus>();
constexpr std::size_t kHeartbeat = dds::topic_index<msg::Heartbeat>();

template <typename T>
T as(const std::vector<unsigned char>& bytes) {
  T v;
  std::memcpy(&v, bytes.data(), sizeof v);
  return v;
}

// Every per-actuator rig type has `uint32 actuator_id` after the three header fields.
uint32_t actuator_of(const void* sample) {
  static_assert(offsetof(msg::Measurement, actuator_id) == offsetof(msg::Reference, actuator_id));
  static_assert(offsetof(msg::Measurement, actuator_id) == offsetof(msg::DacCommand, actuator_id));
  uint32_t a;
  std::memcpy(&a, static_cast<const char*>(sample) + offsetof(msg::Measurement, actuator_id),
              sizeof a);
  return a;
}

json point_json(const TracePoint& p) {
  return json::array({p.t_ns, p.q_ref_m, p.q_m, p.v_cmd_V, p.v_monitor_V, p.i_A, p.e_m});
}

}  // namespace

LiveState::LiveState(LiveConfig config) : config_(config) {
  if (!(config_.decimation_s >= 0)) throw std::invalid_argument("LiveConfig: decimation_s < 0");
  if (config_.capacity == 0) throw std::invalid_argument("LiveConfig: capacity 0");
}

void LiveState::add_point(Actuator& a, const msg::ObservedPoint& o) {
  const auto dec_ns = static_cast<int64_t>(config_.decimation_s * 1e9);
  if (a.have_point && o.sample_time_ns < a.last_point_t_ns + dec_ns) return;
  TracePoint p;
  p.t_ns = o.sample_time_ns;
  p.q_ref_m = o.q_ref_m;
  p.q_m = o.q_m;
  p.v_cmd_V = o.v_cmd_V;
  p.v_monitor_V = o.v_monitor_V;
  p.i_A = o.i_A;
  p.e_m = p.q_ref_m - p.q_m;
  if (a.ring.size() < config_.capacity) {
    a.ring.push_back(p);
  } else {
    a.ring[a.points % config_.capacity] = p;
  }
  ++a.points;
  a.last_point_t_ns = p.t_ns;
  a.have_point = true;
}

void LiveState::on_observation(const msg::Observation& o, int64_t writer, int64_t wall_ns) {
  own_losses_.observe(std::string(dds::topic_names::kObservation), writer,
                      std::to_string(o.actuator_id), o.seq);
  Actuator& a = actuators_[o.actuator_id];
  const auto keep = [&](uint32_t bit, std::size_t topic, const auto& sample) {
    if (!(o.present & bit)) return;
    const auto* bytes = reinterpret_cast<const unsigned char*>(&sample);
    Latest& l = a.latest[topic];
    l.bytes.assign(bytes, bytes + sizeof sample);
    l.wall_ns = wall_ns;
  };
  keep(hasel_OBS_REFERENCE, kReference, o.reference);
  keep(hasel_OBS_MEASUREMENT, kMeasurement, o.measurement);
  keep(hasel_OBS_VOLTAGE_COMMAND, kVoltageCommand, o.voltage_command);
  keep(hasel_OBS_CONTROLLER_STATUS, kControllerStatus, o.controller_status);
  keep(hasel_OBS_AMPLIFIER_STATUS, kAmplifierStatus, o.amplifier_status);
  const uint32_t n = std::min<uint32_t>(o.n_points, hasel_OBSERVATION_POINTS);
  for (uint32_t k = 0; k < n; ++k) add_point(a, o.points[k]);
}

void LiveState::on_sample(std::size_t topic, const void* sample, int64_t writer, int64_t wall_ns) {
  if (topic == kObservationTopic) {
    std::lock_guard<std::mutex> lock(mutex_);
    ++samples_;
    on_observation(*static_cast<const msg::Observation*>(sample), writer, wall_ns);
    return;
  }
  if (topic >= std::size(dds::kAllTopics)) throw std::out_of_range("LiveState: topic index");
  const dds::TopicInfo& info = dds::kAllTopics[topic];
  const auto* bytes = static_cast<const unsigned char*>(sample);
  std::lock_guard<std::mutex> lock(mutex_);
  ++samples_;
  if (info.per_actuator) {
    own_losses_.observe(std::string(info.name), writer, recording::rig_instance_key(topic, sample),
                        recording::rig_seq(sample));
  }
  if (topic == kHeartbeat) {
    const auto& hb = *static_cast<const msg::Heartbeat*>(sample);
    Service& s = services_[std::string(dds::get_string(hb.service))];
    s.bytes.assign(bytes, bytes + sizeof hb);
    s.wall_ns = wall_ns;
    ++s.beats;
    return;
  }
  if (!info.per_actuator) return;
  Actuator& a = actuators_[actuator_of(sample)];
  Latest& l = a.latest[topic];
  l.bytes.assign(bytes, bytes + info.sample_size);
  l.wall_ns = wall_ns;
  if (topic == kReference) {
    a.join.on_reference(*static_cast<const msg::Reference*>(sample));
    a.join.take_ready([&](const msg::ObservedPoint& p) { add_point(a, p); });
  } else if (topic == kVoltageCommand) {
    a.join.on_voltage_command(*static_cast<const msg::VoltageCommand*>(sample));
    a.join.take_ready([&](const msg::ObservedPoint& p) { add_point(a, p); });
  } else if (topic == kMeasurement) {
    const auto dec_ns = static_cast<int64_t>(config_.decimation_s * 1e9);
    a.join.on_measurement(*static_cast<const msg::Measurement*>(sample), dec_ns);
  }
}

void LiveState::end_drain(int64_t wall_ns) {
  std::lock_guard<std::mutex> lock(mutex_);
  for (auto& entry : actuators_) {
    auto& a = entry.second;  // not a structured binding: C++17 lambdas cannot capture those
    a.join.end_drain([&](const msg::ObservedPoint& p) { add_point(a, p); }, wall_ns);
  }
}

void LiveState::set_recorder_losses(const std::vector<recording::StreamStats>& streams,
                                    const std::string& source) {
  std::lock_guard<std::mutex> lock(mutex_);
  recorder_losses_ = streams;
  recorder_source_ = source;
}

json LiveState::update(Cursor& cursor, int64_t wall_ns) const {
  std::lock_guard<std::mutex> lock(mutex_);
  json out;
  out["update"] = cursor.updates++;
  out["wall_ns"] = wall_ns;
  out["samples"] = samples_;
  json acts = json::object();
  uint64_t deadline_misses = 0, watchdog_trips = 0;
  for (const auto& [id, a] : actuators_) {
    json aj;
    uint64_t& next = cursor.next[id];
    const uint64_t oldest = a.points > a.ring.size() ? a.points - a.ring.size() : 0;
    if (next < oldest) next = oldest;
    json pts = json::array();
    for (uint64_t k = next; k < a.points; ++k)
      pts.push_back(point_json(a.ring[k % config_.capacity]));
    next = a.points;
    aj["points"] = std::move(pts);
    json latest = json::object();
    for (const auto& [topic, l] : a.latest) {
      json s = sample_json(topic, l.bytes.data());
      s["age_s"] = static_cast<double>(wall_ns - l.wall_ns) * 1e-9;
      // Exact in JavaScript too (a double holds CLOCK_REALTIME ns only to 256 ns).
      s["sample_time_ns_text"] = std::to_string(s["sample_time_ns"].get<int64_t>());
      latest[std::string(dds::kAllTopics[topic].name)] = std::move(s);
    }
    if (auto it = a.latest.find(kControllerStatus); it != a.latest.end())
      deadline_misses += as<msg::ControllerStatus>(it->second.bytes).deadline_misses;
    if (auto it = a.latest.find(kAmplifierStatus); it != a.latest.end())
      watchdog_trips += as<msg::AmplifierStatus>(it->second.bytes).watchdog_trips;
    aj["latest"] = std::move(latest);
    acts[std::to_string(id)] = std::move(aj);
  }
  out["actuators"] = std::move(acts);
  json services = json::array();
  for (const auto& [name, s] : services_) {
    json sj = sample_json(kHeartbeat, s.bytes.data());
    const double age = static_cast<double>(wall_ns - s.wall_ns) * 1e-9;
    sj["age_s"] = age;
    sj["stale"] = age > config_.stale_after_s;
    sj["beats"] = s.beats;
    services.push_back(std::move(sj));
  }
  out["services"] = std::move(services);
  uint64_t rec_lost = 0, rec_received = 0;
  for (const auto& s : recorder_losses_) {
    rec_lost += s.lost;
    rec_received += s.received;
  }
  out["counters"] = {
      {"deadline_misses", deadline_misses},
      {"watchdog_trips", watchdog_trips},
      {"observer_lost", own_losses_.total_lost()},
      {"observer_received", own_losses_.total_received()},
      {"recorder_lost", rec_lost},
      {"recorder_received", rec_received},
      {"recorder_source", recorder_source_},
  };
  return out;
}

std::vector<TracePoint> LiveState::trace(uint32_t actuator) const {
  std::lock_guard<std::mutex> lock(mutex_);
  std::vector<TracePoint> out;
  auto it = actuators_.find(actuator);
  if (it == actuators_.end()) return out;
  const Actuator& a = it->second;
  const uint64_t oldest = a.points > a.ring.size() ? a.points - a.ring.size() : 0;
  for (uint64_t k = oldest; k < a.points; ++k) out.push_back(a.ring[k % config_.capacity]);
  return out;
}

uint64_t LiveState::samples() const {
  std::lock_guard<std::mutex> lock(mutex_);
  return samples_;
}

}  // namespace hasel::observe
