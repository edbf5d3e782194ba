// One fully populated sample per topic type, and a tuple view of its fields for comparison
// (memcmp is wrong: padding bytes of received samples are unspecified).
#pragma once

#include <cstdint>
#include <cstring>
#include <string>
#include <string_view>
#include <tuple>

#include "hasel/dds/strings.hpp"
#include "hasel/dds/topics.hpp"

namespace hasel::dds::test {

template <typename T>
T zeroed() {
  T s;
  std::memset(&s, 0, sizeof s);
  return s;
}

template <typename T>
void fill_header(T& s, uint32_t k) {
  s.seq = 1000 + k;
  s.sample_time_ns = 1'700'000'000'000'000'000LL + k;
  s.source_time_ns = 1'699'999'999'999'000'000LL + k;
}

// make(k): a sample whose every field depends on k (and actuator id k where keyed).
inline msg::DacCommand make(msg::DacCommand*, uint32_t k) {
  auto s = zeroed<msg::DacCommand>();
  fill_header(s, k);
  s.actuator_id = k;
  s.dac_V = 0.5 + k;
  return s;
}
inline auto fields(const msg::DacCommand& s) {
  return std::make_tuple(s.seq, s.sample_time_ns, s.source_time_ns, s.actuator_id, s.dac_V);
}

inline msg::AdcFrame make(msg::AdcFrame*, uint32_t k) {
  auto s = zeroed<msg::AdcFrame>();
  fill_header(s, k);
  s.actuator_id = k;
  s.tick = 77 + k;
  s.laser_V = 1.25 + k;
  s.current_monitor_V = -2.5 + k;
  s.voltage_monitor_V = 9.75 + k;
  return s;
}
inline auto fields(const msg::AdcFrame& s) {
  return std::make_tuple(s.seq, s.sample_time_ns, s.source_time_ns, s.actuator_id, s.tick,
                         s.laser_V, s.current_monitor_V, s.voltage_monitor_V);
}

inline msg::Reference make(msg::Reference*, uint32_t k) {
  auto s = zeroed<msg::Reference>();
  fill_header(s, k);
  s.actuator_id = k;
  s.q_ref_m = 1e-3 * k;
  s.dq_ref_mps = -2e-3 * k;
  s.ddq_ref_mps2 = 3e-3 + k;
  return s;
}
inline auto fields(const msg::Reference& s) {
  return std::make_tuple(s.seq, s.sample_time_ns, s.source_time_ns, s.actuator_id, s.q_ref_m,
                         s.dq_ref_mps, s.ddq_ref_mps2);
}

inline msg::Measurement make(msg::Measurement*, uint32_t k) {
  auto s = zeroed<msg::Measurement>();
  fill_header(s, k);
  s.actuator_id = k;
  s.q_m = 0.001 * k;
  s.i_A = 1e-6 * k;
  s.v_monitor_V = 5000.0 + k;
  s.q_est_m = 0.0011 * k;
  s.p_est_kgmps = -1e-5 * k;
  s.Q_est_C = 2e-7 * k;
  s.flags = hasel_MEAS_FLAG_DROPOUT | hasel_MEAS_FLAG_SATURATED;
  return s;
}
inline auto fields(const msg::Measurement& s) {
  return std::make_tuple(s.seq, s.sample_time_ns, s.source_time_ns, s.actuator_id, s.q_m, s.i_A,
                         s.v_monitor_V, s.q_est_m, s.p_est_kgmps, s.Q_est_C, s.flags);
}

inline msg::VoltageCommand make(msg::VoltageCommand*, uint32_t k) {
  auto s = zeroed<msg::VoltageCommand>();
  fill_header(s, k);
  s.actuator_id = k;
  s.v_cmd_V = 6000.0 + k;
  return s;
}
inline auto fields(const msg::VoltageCommand& s) {
  return std::make_tuple(s.seq, s.sample_time_ns, s.source_time_ns, s.actuator_id, s.v_cmd_V);
}

inline msg::ControllerStatus make(msg::ControllerStatus*, uint32_t k) {
  auto s = zeroed<msg::ControllerStatus>();
  fill_header(s, k);
  s.actuator_id = k;
  s.mode = hasel_CONTROLLER_CLOSED_LOOP;
  s.integral_state = 0.125 * k;
  s.error_m = -1e-4 * k;
  s.saturated = true;
  s.deadline_misses = 3 + k;
  s.latency_p50_ns = 50'000 + k;
  s.latency_p99_ns = 99'000 + k;
  s.latency_max_ns = 250'000 + k;
  return s;
}
inline auto fields(const msg::ControllerStatus& s) {
  return std::make_tuple(s.seq, s.sample_time_ns, s.source_time_ns, s.actuator_id,
                         static_cast<int>(s.mode), s.integral_state, s.error_m, s.saturated,
                         s.deadline_misses, s.latency_p50_ns, s.latency_p99_ns, s.latency_max_ns);
}

inline msg::AmplifierStatus make(msg::AmplifierStatus*, uint32_t k) {
  auto s = zeroed<msg::AmplifierStatus>();
  fill_header(s, k);
  s.actuator_id = k;
  s.state = hasel_AMPLIFIER_WATCHDOG;
  s.output_V = 0.0;
  set_string(s.reason, "watchdog: no command for 20 ms (actuator " + std::to_string(k) + ")");
  s.watchdog_trips = 2 + k;
  return s;
}
inline auto fields(const msg::AmplifierStatus& s) {
  return std::make_tuple(s.seq, s.sample_time_ns, s.source_time_ns, s.actuator_id,
                         static_cast<int>(s.state), s.output_V, std::string(get_string(s.reason)),
                         s.watchdog_trips);
}

inline msg::Heartbeat make(msg::Heartbeat*, uint32_t k) {
  auto s = zeroed<msg::Heartbeat>();
  fill_header(s, k);
  set_string(s.service, "controller-" + std::to_string(k));
  s.state = hasel_SERVICE_DEGRADED;
  s.pid = 4242 + static_cast<int32_t>(k);
  s.uptime_ns = 123'456'789 + k;
  return s;
}
inline auto fields(const msg::Heartbeat& s) {
  return std::make_tuple(s.seq, s.sample_time_ns, s.source_time_ns,
                         std::string(get_string(s.service)), static_cast<int>(s.state), s.pid,
                         s.uptime_ns);
}

inline msg::EStop make(msg::EStop*, uint32_t k) {
  auto s = zeroed<msg::EStop>();
  fill_header(s, k);
  set_string(s.source, "monitor-" + std::to_string(k));
  s.actuator_id = hasel_ALL_ACTUATORS;
  s.latched = true;
  set_string(s.reason, "over-voltage on actuator " + std::to_string(k));
  return s;
}
inline auto fields(const msg::EStop& s) {
  return std::make_tuple(s.seq, s.sample_time_ns, s.source_time_ns,
                         std::string(get_string(s.source)), s.actuator_id, s.latched,
                         std::string(get_string(s.reason)));
}

inline msg::SimTruth make(msg::SimTruth*, uint32_t k) {
  auto s = zeroed<msg::SimTruth>();
  fill_header(s, k);
  s.actuator_id = k;
  s.q_m = 0.002 * k;
  s.p_kgmps = 3e-6 * k;
  s.Q_C = 4e-7 * k;
  s.v_applied_V = 7000.0 + k;
  s.i_A = 5e-6 * k;
  s.H_J = 0.01 * k;
  s.load_mass_kg = 0.2 + k;
  return s;
}
inline auto fields(const msg::SimTruth& s) {
  return std::make_tuple(s.seq, s.sample_time_ns, s.source_time_ns, s.actuator_id, s.q_m, s.p_kgmps,
                         s.Q_C, s.v_applied_V, s.i_A, s.H_J, s.load_mass_kg);
}

inline msg::LoadEvent make(msg::LoadEvent*, uint32_t k) {
  auto s = zeroed<msg::LoadEvent>();
  fill_header(s, k);
  s.actuator_id = k;
  s.apply_time_ns = 5'000'000'000LL + k;
  s.delta_mass_kg = 0.05 * k;
  s.new_mass_kg = 0.25 + k;
  return s;
}
inline auto fields(const msg::LoadEvent& s) {
  return std::make_tuple(s.seq, s.sample_time_ns, s.source_time_ns, s.actuator_id, s.apply_time_ns,
                         s.delta_mass_kg, s.new_mass_kg);
}

inline msg::ClockTick make(msg::ClockTick*, uint32_t k) {
  auto s = zeroed<msg::ClockTick>();
  fill_header(s, k);
  s.tick = 10'000 + k;
  s.dt_ns = 1'000'000;
  return s;
}
inline auto fields(const msg::ClockTick& s) {
  return std::make_tuple(s.seq, s.sample_time_ns, s.source_time_ns, s.tick, s.dt_ns);
}

inline msg::CycleDone make(msg::CycleDone*, uint32_t k) {
  auto s = zeroed<msg::CycleDone>();
  fill_header(s, k);
  set_string(s.service, "controller");
  s.actuator_id = k;
  s.tick = 10'000 + k;
  return s;
}
inline auto fields(const msg::CycleDone& s) {
  return std::make_tuple(s.seq, s.sample_time_ns, s.source_time_ns,
                         std::string(get_string(s.service)), s.actuator_id, s.tick);
}

// A JSON text close to the 64 KiB bound, so the round trip also covers fragmentation.
inline std::string big_json(uint32_t k) {
  std::string j = "{\"run\":" + std::to_string(k) + ",\"pad\":\"";
  j.append(hasel_CONFIG_JSON_LEN - j.size() - 2, static_cast<char>('a' + k % 26));
  j += "\"}";
  return j;
}

// RunConfig is 64 KiB, fine on the test thread's stack.
inline msg::RunConfig make(msg::RunConfig*, uint32_t k) {
  auto s = zeroed<msg::RunConfig>();
  fill_header(s, k);
  set_string(s.run_id, "run-2024-" + std::to_string(k));
  set_string(s.service, "plant-sim");
  set_string(s.config_json, big_json(k));
  return s;
}
inline auto fields(const msg::RunConfig& s) {
  return std::make_tuple(s.seq, s.sample_time_ns, s.source_time_ns,
                         std::string(get_string(s.run_id)), std::string(get_string(s.service)),
                         std::string(get_string(s.config_json)));
}

template <typename T>
T make_sample(uint32_t k) {
  return make(static_cast<T*>(nullptr), k);
}

}  // namespace hasel::dds::test
