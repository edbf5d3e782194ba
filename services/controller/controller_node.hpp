// Controller node (no DDS): Reference (latched) + Measurement (trigger) -> VoltageCommand and
// ControllerStatus, with control::IdaPbcController (paper eq. 23 + integral action).
//
// The state estimator lives in sensor_acquisition (Measurement carries q_est, p_est, Q_est):
// the controller only applies the control law, as control::ControllerNode does after its
// estimators. A feedforward lead is served by extrapolating the latest reference
// (q + dq L + ddq L^2 / 2), since the reference arrives as samples, not as a function.
//
// Resume after a stall: when consecutive measurements are more than `resume_gap_periods`
// control periods apart (the process was not scheduled, or the sensor stream stopped), the
// amplifier's watchdog has meanwhile ramped the output down and the stroke has fallen. Handing
// the law the full error at once makes it fire a saturated pulse: measured on the real-time rig,
// a 60 ms stall on the 0.5 mm plateau overshot to 1.06 mm. Instead the reference re-approaches
// from the measured stroke along a raised cosine: q_r(t) = q_ref(t) + d0 (1 + cos(pi u)) / 2,
// u = (t - t0) / T, d0 = q(t0) - q_ref(t0), T = (pi/2) |d0| / resume_rate (peak speed
// resume_rate, at least 50 ms), with its velocity and acceleration, until t0 + T (a bumpless
// resume); a stall is a gap in sample time or, in real time, in this process's own wall clock.
// A stroke outside the band between where the re-approach began and where it is now, by more
// than resume_reanchor (the stale samples of a burst come first, then the fallen stroke; or the
// stroke fell back, or ran ahead), or off the reference by that much when it ends, restarts it
// from there. A stroke that merely lags inside the band keeps it: a restart begins at zero
// speed, and under load (late samples, watchdog trips) restarts on every lag made the approach
// crawl, 0.5 s for 0.5 mm. The
// electrodes were discharged meanwhile, and the law's charge loop alone would fire a burst at
// V_max to recharge them (4 ms at 8-10 kV, an overshoot to 0.65-0.86 mm with the re-approach
// alone): during the re-approach the command rises by at most resume_slew from the measured
// voltage (it may always fall), but after a stall it may return at once to the voltage the
// amplifier applied before it (the voltage monitor's last reading while the amplifier followed
// the commands), as long as that reading is at most kFloorMaxAge_s old, and never above V*,
// the voltage that holds the reference statically (IdaPbcController::equilibrium), so the floor
// alone cannot carry the stroke past the reference. Rising from 0 V instead lost the plateau:
// measured on the real-time rig, a 10.5 ms scheduling stall on the 4 mm plateau let the
// watchdog ramp the output to 0 V, and the command's rise from there at 50 kV/s took 120 ms
// back to the 6 kV that holds 4 mm, while the stroke fell to 0.28 mm. An amplifier outage
// (below), an older reading (a long stall, a run of stalls), and references that have just
// come back after a loss get no floor. An e-stop is the amplifier's own latch: what the
// controller commands meanwhile is not applied.
//
// The same happens when the amplifier stops applying the commands while this process runs on
// (its watchdog trips when the commands come late, an e-stop): the stroke falls and the law,
// integral included, keeps pushing. With two CPU hogs beside the real-time rig the watchdog
// once held the output near 0 V for tens of ms with no stall here, and the stroke overshot to
// 0.70 mm when the amplifier came back. So a voltage monitor below half the last command
// (which is above kOutageMinCommand_V) for resume_outage_periods samples in a row starts a
// re-approach too (counted in resumes() and outages()). The amplifier's own current limit
// lags a 10 kV step by about 3 ms, well inside the 10 periods.
//
// Bumpless (re)start (`bumpless_start`): a controller whose first sample with a reference finds
// the actuator loaded (voltage monitor above kLoaded_V or stroke above resume_reanchor_m: it
// restarted while another instance, or its predecessor, held the actuator up) or, started
// mid-run (set_started_mid_run: the plant's run began well before this process), off the
// reference by more than resume_reanchor_m (it restarted after the output had fallen to 0 V
// while the reference stayed on a plateau) starts from the measured state: a re-approach from
// the measured stroke as after a stall, its command slew-limited from the measured voltage,
// and the integral state set so that the first command equals the measured voltage
// (IdaPbcController::initialise_output). At rest at the run's start (the normal start, a step
// scenario included) nothing changes.
//
// Reference lost (`reference_timeout_s`): a reference older than that (by its sample time
// against the measurement's) means the reference generator is dead or stalled. The controller
// holds position: the last reference's stroke with zero rates, mode HOLD, counted in
// reference_losses(). When references come again it re-approaches the new one from the
// measured stroke (a restarted generator may resume elsewhere on the trajectory).
#pragma once

#include <cstdint>
#include <optional>

#include "hasel/control/controller.hpp"
#include "hasel/dds/topics.hpp"
#include "hasel/model/model_file.hpp"

namespace hasel::services {

struct ControllerServiceConfig {
  uint32_t actuator_id = 0;
  model::ModelParams model = model::default_rig_params();
  control::ControllerConfig controller;
  double resume_gap_periods = 10;     ///< a larger gap between measurements is a stall; 0: off
  double resume_rate_mps = 5e-3;      ///< peak speed of the re-approach after a stall [m/s]
  double resume_slew_V_per_s = 5e4;   ///< and the largest rise of the command meanwhile [V/s]
  double resume_reanchor_m = 5e-5;    ///< deviation from the re-approach that restarts it [m]
  double resume_outage_periods = 10;  ///< amplifier not following this long: re-approach; 0: off
  bool bumpless_start = true;         ///< a loaded first sample: start from the measured state
  double reference_timeout_s = 0.1;   ///< an older reference is lost: hold position; 0: off
};

class ControllerServiceNode {
 public:
  explicit ControllerServiceNode(const ControllerServiceConfig& cfg);

  void on_reference(const msg::Reference& r) { ref_ = r; }
  /// This process started after the run had begun (a restart): see the bumpless start.
  void set_started_mid_run(bool mid_run) { mid_run_ = mid_run; }
  bool has_reference() const { return ref_.has_value(); }
  const std::optional<msg::Reference>& reference() const { return ref_; }

  struct Output {
    msg::VoltageCommand command;
    msg::ControllerStatus status;
  };
  /// Trigger. Without any reference yet: HOLD at 0 V. Non-finite estimates: FAULT (the law's
  /// safe fallback). Latency fields of the status are left to the service. `wall_ns` (real
  /// time: the monotonic clock when the sample is processed; 0 in lockstep) detects a stall of
  /// this process too: after it, the queued samples arrive in a burst, 1 ms apart in sample time.
  Output step(const msg::Measurement& m, int64_t wall_ns = 0);

  const control::IdaPbcController& law() const { return ctl_; }
  /// Stalls seen (re-approaches started) and whether one is under way.
  uint64_t resumes() const { return resumes_; }
  uint64_t outages() const { return outages_; }  ///< of those, started by an amplifier outage
  static constexpr double kOutageMinCommand_V = 500.0;
  static constexpr double kLoaded_V = 100.0;  ///< a monitor above this at start: loaded
  /// After a stall the command may return at once to the voltage applied before it, from a
  /// reading at most this old.
  static constexpr double kFloorMaxAge_s = 0.1;
  bool resuming() const { return resume_.has_value(); }
  bool bumpless_started() const { return bumpless_; }
  bool reference_lost() const { return ref_lost_; }
  uint64_t reference_losses() const { return reference_losses_; }

 private:
  ControllerServiceConfig cfg_;
  control::IdaPbcController ctl_;
  std::optional<msg::Reference> ref_;
  bool started_ = false, initialised_ = false, bumpless_ = false, ref_lost_ = false;
  bool mid_run_ = false;
  uint64_t reference_losses_ = 0;
  int64_t t0_ns_ = 0;
  int64_t last_ns_ = 0, last_wall_ns_ = 0;
  uint64_t seq_ = 0;
  // After a short stall the command may go at once up to v_V, until the reading it came from
  // is kFloorMaxAge_s old (sample time; wall clock in real time, 0: unbounded).
  struct Floor {
    double v_V = 0;
    int64_t until_ns = 0, until_wall_ns = 0;
  };
  struct Resume {
    double t0_s, offset_m, duration_s;
    double v_last_V;  // the command's rise is slew-limited from the measured voltage
    Floor floor;
  };
  // The voltage monitor's last reading while the amplifier followed the commands, and when.
  struct Following {
    double v_V = 0;
    int64_t sample_ns = 0, wall_ns = 0;
  };
  std::optional<Resume> resume_;
  uint64_t resumes_ = 0, outages_ = 0;
  double last_cmd_V_ = 0;
  Following following_;
  int64_t amp_out_samples_ = 0;
};

}  // namespace hasel::services
