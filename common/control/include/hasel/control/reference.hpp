// Reference trajectories q*(t) for the closed-loop experiments of the paper (Section V):
// successive ramps (Fig. 8), sines (Figs. 9-10), steps and holds (Fig. 11), plus multi-sines and
// chirps for identification-style runs. Pure functions of time: the controller node asks for a
// sample at the time it is given, never reads a clock.
//
// A Trajectory is a sequence of segments laid end to end. Each segment starts where the previous
// one ended (hold, ramp, step) or defines its own level (sine, multisine, chirp: offset +
// oscillation; the user makes it continuous, e.g. a sine with phase -90 deg starting at its
// minimum). Every sample carries q*, dq*/dt and d2q*/dt2 so that a feedforward can use them.
#pragma once

#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>
#include <vector>

namespace hasel::control {

struct RefSample {
  double q_m = 0;       ///< q*            [m]
  double dq_mps = 0;    ///< dq*/dt        [m/s]
  double ddq_mps2 = 0;  ///< d2q*/dt2      [m/s^2]
  int segment = -1;     ///< index of the active segment (-1 before the first/after the last)
};

enum class SegmentKind { kHold, kRamp, kStep, kSine, kMultiSine, kChirp };
const char* to_string(SegmentKind k);

struct SineComponent {
  double amplitude_m = 0;
  double frequency_Hz = 0;
  double phase_rad = 0;
};

struct Segment {
  SegmentKind kind = SegmentKind::kHold;
  std::string label;
  double duration_s = 0;
  // hold: keeps the previous end value. ramp/step: goes to `to_m` (a step jumps at the start and
  // holds for duration_s).
  double to_m = 0;
  // sine, multisine, chirp: offset + sum of components.
  double offset_m = 0;
  std::vector<SineComponent> components;  ///< sine: one; multisine: several
  double chirp_f0_Hz = 0, chirp_f1_Hz = 0, chirp_amplitude_m = 0, chirp_phase_rad = 0;
  // Filled by Trajectory: start time and the value it starts from.
  double t0_s = 0;
  double from_m = 0;
};

class Trajectory {
 public:
  Trajectory() = default;
  explicit Trajectory(double start_m) : start_m_(start_m), end_m_(start_m) {}

  Trajectory& hold(double duration_s, std::string label = "");
  Trajectory& ramp(double to_m, double duration_s, std::string label = "");
  Trajectory& step(double to_m, double hold_s, std::string label = "");
  Trajectory& sine(double offset_m, double amplitude_m, double frequency_Hz, double duration_s,
                   double phase_rad = 0, std::string label = "");
  Trajectory& multisine(double offset_m, std::vector<SineComponent> components, double duration_s,
                        std::string label = "");
  /// Linear chirp from f0 to f1 over the duration.
  Trajectory& chirp(double offset_m, double amplitude_m, double f0_Hz, double f1_Hz,
                    double duration_s, double phase_rad = 0, std::string label = "");

  RefSample operator()(double t_s) const;
  double duration_s() const { return end_t_; }
  const std::vector<Segment>& segments() const { return segs_; }
  double start_m() const { return start_m_; }

 private:
  Trajectory& push(Segment s, double end_value);
  double start_m_ = 0;
  double end_m_ = 0;
  double end_t_ = 0;
  std::vector<Segment> segs_;
};

/// Parses a reference JSON array: [{"type":"ramp","to_m":..,"duration_s":..}, ...].
/// Keys per type: hold {duration_s}; ramp {to_m, duration_s}; step {to_m, duration_s};
/// sine {offset_m, amplitude_m, frequency_Hz, duration_s | periods, phase_deg?};
/// multisine {offset_m, components:[{amplitude_m, frequency_Hz, phase_deg?}], duration_s};
/// chirp {offset_m, amplitude_m, f0_Hz, f1_Hz, duration_s, phase_deg?}; all take "label"?.
/// Throws std::invalid_argument("<source>: reference[i].key: ...").
Trajectory parse_trajectory(const nlohmann::json& j, double start_m, const std::string& source);

}  // namespace hasel::control
