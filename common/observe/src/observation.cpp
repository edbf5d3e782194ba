#include "hasel/observe/observation.hpp"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <iterator>
#include <stdexcept>
#include <string>

namespace hasel::observe {

namespace {

// References kept for the join: 2 s at 1 kHz. A reader that was not scheduled for a while
// takes a burst, and its References all come before its Measurements (the tap's reader order):
// a shorter window lost the early ones and joined the newest reference instead.
constexpr std::size_t kRecentRefs = 2048;
constexpr std::size_t kPoints = hasel_OBSERVATION_POINTS;

template <typename T>
T copy_of(const void* sample) {
  T v;
  std::memcpy(&v, sample, sizeof v);
  return v;
}

}  // namespace

void TraceJoin::on_reference(const msg::Reference& r) {
  recent_refs_[r.sample_time_ns] = r.q_ref_m;
  while (recent_refs_.size() > kRecentRefs) recent_refs_.erase(recent_refs_.begin());
  last_ref_m_ = r.q_ref_m;
  if (!have_ref_ || r.sample_time_ns > last_ref_t_ns_) last_ref_t_ns_ = r.sample_time_ns;
  have_ref_ = true;
}

void TraceJoin::on_voltage_command(const msg::VoltageCommand& c) {
  recent_cmds_[c.sample_time_ns] = c.v_cmd_V;
  while (recent_cmds_.size() > kRecentRefs) recent_cmds_.erase(recent_cmds_.begin());
  if (!have_cmd_ || c.sample_time_ns > last_cmd_t_ns_) last_cmd_t_ns_ = c.sample_time_ns;
  have_cmd_ = true;
}

bool TraceJoin::on_measurement(const msg::Measurement& m, int64_t decimation_ns) {
  if (have_point_ && m.sample_time_ns < last_point_t_ns_ + decimation_ns) return false;
  msg::ObservedPoint p{};
  p.sample_time_ns = m.sample_time_ns;
  p.q_m = m.q_m;
  p.v_monitor_V = m.v_monitor_V;
  p.i_A = m.i_A;
  if (waiting_.size() >= kMaxWaiting) {
    waiting_.pop_front();
    ++dropped_;
  }
  waiting_.push_back({p, -1});
  last_point_t_ns_ = m.sample_time_ns;
  have_point_ = true;
  return true;
}

msg::ObservedPoint TraceJoin::joined(msg::ObservedPoint p) const {
  // The reference and the command of this sample time, else the latest ones before it (a
  // reference older than the kept ones: the latest received; a command: 0 V, none yet).
  auto r = recent_refs_.upper_bound(p.sample_time_ns);
  p.q_ref_m = r == recent_refs_.begin() ? last_ref_m_ : std::prev(r)->second;
  auto c = recent_cmds_.upper_bound(p.sample_time_ns);
  p.v_cmd_V = c == recent_cmds_.begin() ? 0.0 : std::prev(c)->second;
  return p;
}

void TraceJoin::take_ready(const Emit& emit) {
  // Ready: the command and the reference of its sample time (or later ones) have arrived; they
  // come from different writers, so either may be the later one.
  while (!waiting_.empty() && have_cmd_ && have_ref_ &&
         waiting_.front().point.sample_time_ns <= std::min(last_cmd_t_ns_, last_ref_t_ns_)) {
    emit(joined(waiting_.front().point));
    waiting_.pop_front();
  }
}

void TraceJoin::end_drain(const Emit& emit, int64_t now_ns, bool all) {
  take_ready(emit);
  while (!waiting_.empty() && (all || (waiting_.front().since_ns >= 0 &&
                                       now_ns - waiting_.front().since_ns >= kMaxWaitNs))) {
    emit(joined(waiting_.front().point));
    waiting_.pop_front();
  }
  for (Waiting& w : waiting_) {
    if (w.since_ns < 0) w.since_ns = now_ns;
  }
}

ObservationBuilder::ObservationBuilder(ObservationConfig config) : config_(config) {
  if (!(config_.decimation_s >= 0 && std::isfinite(config_.decimation_s)))
    throw std::invalid_argument("ObservationConfig: decimation_s " +
                                std::to_string(config_.decimation_s) + " is not >= 0");
  if (!(config_.rate_hz > 0 && config_.rate_hz <= 1000))
    throw std::invalid_argument("ObservationConfig: rate_hz " + std::to_string(config_.rate_hz) +
                                " outside (0, 1000]");
  if (config_.max_pending < kPoints)
    throw std::invalid_argument("ObservationConfig: max_pending below one Observation's " +
                                std::to_string(kPoints) + " points");
  decimation_ns_ = static_cast<int64_t>(std::llround(config_.decimation_s * 1e9));
  period_ns_ = static_cast<int64_t>(std::llround(1e9 / config_.rate_hz));
}

bool ObservationBuilder::on_sample(std::size_t topic, const void* sample) {
  static constexpr std::size_t kRef = dds::topic_index<msg::Reference>();
  static constexpr std::size_t kMeas = dds::topic_index<msg::Measurement>();
  static constexpr std::size_t kCmd = dds::topic_index<msg::VoltageCommand>();
  static constexpr std::size_t kCtl = dds::topic_index<msg::ControllerStatus>();
  static constexpr std::size_t kAmp = dds::topic_index<msg::AmplifierStatus>();
  if (topic != kRef && topic != kMeas && topic != kCmd && topic != kCtl && topic != kAmp)
    return false;
  // Every per-actuator rig type has `uint32 actuator_id` after the three header fields.
  uint32_t id;
  std::memcpy(&id, static_cast<const char*>(sample) + offsetof(msg::Measurement, actuator_id),
              sizeof id);
  Actuator& a = actuators_[id];
  msg::Observation& o = a.latest;
  o.actuator_id = id;
  if (topic == kRef) {
    o.reference = copy_of<msg::Reference>(sample);
    o.present |= hasel_OBS_REFERENCE;
    a.join.on_reference(o.reference);
  } else if (topic == kCmd) {
    o.voltage_command = copy_of<msg::VoltageCommand>(sample);
    o.present |= hasel_OBS_VOLTAGE_COMMAND;
    a.join.on_voltage_command(o.voltage_command);
  } else if (topic == kCtl) {
    o.controller_status = copy_of<msg::ControllerStatus>(sample);
    o.present |= hasel_OBS_CONTROLLER_STATUS;
  } else if (topic == kAmp) {
    o.amplifier_status = copy_of<msg::AmplifierStatus>(sample);
    o.present |= hasel_OBS_AMPLIFIER_STATUS;
  } else {
    o.measurement = copy_of<msg::Measurement>(sample);
    o.present |= hasel_OBS_MEASUREMENT;
    o.sample_time_ns = o.source_time_ns = o.measurement.sample_time_ns;
    a.join.on_measurement(o.measurement, decimation_ns_);
  }
  a.fresh = true;
  return true;
}

void ObservationBuilder::take_due(int64_t now_ns,
                                  const std::function<void(const msg::Observation&)>& emit,
                                  bool all) {
  for (auto& entry : actuators_) {
    // A named reference, not a structured binding: C++17 lambdas cannot capture those.
    auto& a = entry.second;
    a.join.end_drain(
        [&](const msg::ObservedPoint& p) {
          if (a.pending.size() >= config_.max_pending) {
            a.pending.erase(a.pending.begin());
            ++dropped_;
          }
          a.pending.push_back(p);
          a.fresh = true;
        },
        now_ns, all);
    const bool time = !a.emitted || now_ns - a.last_emit_ns >= period_ns_;
    // Full batches go out at once; when due, everything pending (or only the latest samples).
    while (a.pending.size() >= kPoints || (a.fresh && (time || all))) {
      msg::Observation& o = a.latest;
      o.decimation_s = config_.decimation_s;
      const std::size_t n = std::min(a.pending.size(), kPoints);
      o.n_points = static_cast<uint32_t>(n);
      std::copy_n(a.pending.begin(), n, o.points);
      std::fill(o.points + n, o.points + kPoints, msg::ObservedPoint{});
      a.pending.erase(a.pending.begin(), a.pending.begin() + static_cast<std::ptrdiff_t>(n));
      emit(o);
      ++o.seq;
      a.fresh = !a.pending.empty();
      a.last_emit_ns = now_ns;
      a.emitted = true;
    }
  }
}

uint64_t ObservationBuilder::points_dropped() const {
  uint64_t n = dropped_;
  for (const auto& [id, a] : actuators_) n += a.join.dropped();
  return n;
}

}  // namespace hasel::observe
