// Amplifier output node (no DDS): VoltageCommand (actuator volts) -> DacCommand (0..10 V into
// a gain_V_per_V = 1000 amplifier), the last safety layer before the hardware.
//
//  * lifecycle: INACTIVE until activate(); the output is exactly 0 V unless ACTIVE;
//  * command acceptance (each rejection counted, the previous target stays):
//      - value: non-finite, or outside [0, v_max_V] (a 1e9 V command is an error, not 10 kV);
//      - time: source_time_ns outside [now - stale_periods T, now + future_periods T]
//        (compared in 128-bit arithmetic: INT64_MIN or INT64_MAX cannot overflow);
//      - writer: a command carries the identity of its DDS writer (publication handle, and
//        whether that writer is the authorised controller, decided by the service from the
//        matched publication's data). An unauthorised writer is rejected; the first authorised
//        writer whose command is accepted is pinned, and another writer is rejected while the
//        pinned one keeps the watchdog fed (a second controller, a rogue with forged
//        user data). The pin is released when the watchdog trips, so a restarted controller
//        (a new writer) takes over after its predecessor fell silent; for kRepinGracePeriods
//        after the trip only the writer that held it may take it again, so a load stall of the
//        controller does not hand the output to another writer that is attacking;
//  * limits: the output moves toward the target by at most slew_V_per_s x min(dt, T) per
//    update (dt: time since the previous update), a bound on dV/dt however late the update;
//  * DAC deadline: the DAC side falls back to 0 V when no DacCommand came for
//    dac_deadline_periods (plant simulator's DAC input; on hardware the external watchdog, see
//    docs/safety.md). After a gap in this node's own updates longer than that (the process was
//    stopped) the output is taken to be 0 V and rises from there at the slew limit;
//  * watchdog: armed by the first accepted command (until then the output is exactly 0 V, so an
//    amplifier activated before its controller's first command has nothing to guard: no trip);
//    then no accepted command for watchdog_periods periods -> WATCHDOG: the output ramps to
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
  /// Output slew bound: 5 V/us, what a 2 mA amplifier (Trek 610E class, the paper's) can drive
  /// into the stack's capacitance (0.4 nF when unzipped; more when zipped, so the amplifier's
  /// own current limit binds first and this bound changes nothing in normal operation).
  double slew_V_per_s = 5e6;
  double ramp_down_V_per_s = 2e6;  ///< v_max -> 0 in 5 ms
  int watchdog_periods = 3;
  int stale_periods = 20;
  int future_periods = 2;        ///< a source time this far ahead of now is accepted
  int dac_deadline_periods = 4;  ///< the DAC side's deadline (plant_simulator's default)
  int64_t period_ns = 1000000;
};

/// Who wrote a command: the DDS publication handle (0: unknown, e.g. an in-process caller that
/// has no writer identity; then only the value and time checks apply) and whether the service
/// found that writer to be the authorised controller.
struct CommandWriter {
  uint64_t handle = 0;
  bool authorised = true;
};

class AmplifierOutputNode {
 public:
  explicit AmplifierOutputNode(const AmplifierOutputConfig& cfg) : cfg_(cfg) {}

  void activate(int64_t now_ns);
  void deactivate();
  /// Latched input. now_ns: arrival time on the node's clock (sample clock in lockstep).
  bool on_command(const msg::VoltageCommand& c, int64_t now_ns, CommandWriter writer = {});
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
  uint64_t rejected() const { return rejected_; }                ///< all rejected commands
  uint64_t rejected_writer() const { return rejected_writer_; }  ///< of those: wrong writer
  uint64_t rejected_time() const { return rejected_time_; }      ///< stale or in the future
  uint64_t rejected_value() const { return rejected_value_; }    ///< non-finite or out of range
  uint64_t pinned_writer() const { return pinned_; }
  static constexpr int64_t kRepinGracePeriods = 20;
  uint32_t watchdog_trips() const { return trips_; }
  uint32_t dac_gaps() const { return dac_gaps_; }  ///< own stalls longer than the DAC deadline
  bool estopped() const { return estop_; }

 private:
  bool reject(uint64_t& counter, const char* why);

  AmplifierOutputConfig cfg_;
  bool active_ = false, estop_ = false, have_cmd_ = false;
  hasel_AmplifierState state_ = hasel_AMPLIFIER_INACTIVE;
  std::string reason_ = "inactive";
  double target_V_ = 0, out_V_ = 0;
  int64_t last_cmd_rx_ns_ = 0, last_cmd_src_ns_ = 0, last_step_ns_ = 0;
  bool stepped_ = false;
  uint64_t seq_ = 0, rejected_ = 0, rejected_writer_ = 0, rejected_time_ = 0, rejected_value_ = 0;
  uint64_t pinned_ = 0;
  /// The writer pinned when the watchdog last tripped, and when: for kRepinGracePeriods after a
  /// trip only it may take the pin again (a stalled controller coming back), after that any
  /// authorised writer (a restarted controller, a new writer, comes up far later than that).
  uint64_t released_ = 0;
  int64_t released_at_ns_ = 0;
  uint32_t trips_ = 0, dac_gaps_ = 0;
};

}  // namespace hasel::services
