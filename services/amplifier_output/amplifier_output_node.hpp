// Amplifier output node (no DDS): VoltageCommand (actuator volts) -> DacCommand (0..10 V into
// a gain_V_per_V = 1000 amplifier), the last safety layer before the hardware.
//
//  * lifecycle: INACTIVE until activate(); the output is exactly 0 V unless ACTIVE;
//  * command acceptance: a non-finite command, or one whose source_time_ns is older than
//    stale_periods periods at the time it arrives, is rejected (counted; the previous target
//    stays);
//  * limits: target clamped to [0, v_max_V]; slew limit slew_V_per_s on the output;
//  * watchdog: no accepted command for watchdog_periods periods -> WATCHDOG: the output ramps to
//    0 V at ramp_down_V_per_s (trips counted); a fresh command resumes ACTIVE;
//  * e-stop (EStop topic for this actuator or ALL_ACTUATORS with latched = true, or the
//    service's SIGUSR1): latched until the process restarts; output ramps to 0 V at
//    ramp_down_V_per_s and stays there.
// Trigger: step(now_ns) (each command in lockstep; each command or timer tick in real time).
#pragma once

#include <cstdint>
#include <string>

#include "hasel/dds/topics.hpp"

namespace hasel::services {

struct AmplifierOutputConfig {
  uint32_t actuator_id = 0;
  double gain_V_per_V = 1000.0;
  double v_max_V = 10000.0;
  double dac_max_V = 10.0;
  double slew_V_per_s = 1e7;        ///< 10 kV per ms: does not bind in normal operation
  double ramp_down_V_per_s = 2e6;   ///< v_max -> 0 in 5 ms
  int watchdog_periods = 3;
  int stale_periods = 20;
  int64_t period_ns = 1000000;
};

class AmplifierOutputNode {
 public:
  explicit AmplifierOutputNode(const AmplifierOutputConfig& cfg) : cfg_(cfg) {}

  void activate(int64_t now_ns);
  void deactivate();
  /// Latched input. now_ns: arrival time on the node's clock (sample clock in lockstep).
  bool on_command(const msg::VoltageCommand& c, int64_t now_ns);
  void on_estop(const msg::EStop& e);
  void estop(const std::string& reason);

  struct Output {
    msg::DacCommand dac;
    msg::AmplifierStatus status;
  };
  /// One output update at now_ns. source_time_ns of the DacCommand is that of the command in
  /// use (end-to-end latency), or now when there is none.
  Output step(int64_t now_ns);

  hasel_AmplifierState state() const { return state_; }
  double output_V() const { return out_V_; }
  uint64_t rejected() const { return rejected_; }
  uint32_t watchdog_trips() const { return trips_; }
  bool estopped() const { return estop_; }

 private:
  AmplifierOutputConfig cfg_;
  bool active_ = false, estop_ = false, have_cmd_ = false;
  hasel_AmplifierState state_ = hasel_AMPLIFIER_INACTIVE;
  std::string reason_ = "inactive";
  double target_V_ = 0, out_V_ = 0;
  int64_t last_cmd_rx_ns_ = 0, last_cmd_src_ns_ = 0, last_step_ns_ = 0;
  bool stepped_ = false;
  uint64_t seq_ = 0, rejected_ = 0;
  uint32_t trips_ = 0;
};

}  // namespace hasel::services
