// Open-loop runs and their summary: the main job of ./run.sh before the distributed rig, and
// helpers shared by the CLI.
#pragma once

#include <string>
#include <vector>

#include "hasel/io/experiment_csv.hpp"
#include "hasel/model/params.hpp"
#include "hasel/sim/simulator.hpp"

namespace hasel::sim {

/// Samples -> experiment CSV columns t_s,v_V,q_m,i_A,p_kgmps,Q_C,H_J,contact; q_m is the
/// stroke the sensor reports (SimPoint::q_meas_m), plus q_true_m when a sensor delay makes
/// them differ.
io::Experiment to_experiment(const std::vector<SimPoint>& pts);

struct StepResponseMetrics {
  double final_m = 0;      ///< displacement at the end of the step phase
  double rise_time_s = 0;  ///< 10 % -> 90 % of final_m
  double overshoot = 0;    ///< (max - final)/final
};
/// Metrics of a step that starts at t_on and ends at t_end (samples inside the window).
StepResponseMetrics step_metrics(const std::vector<SimPoint>& pts, double t_on_s, double t_end_s);

struct OpenLoopDemo {
  double mass_kg = 0.2;
  double step_V = 5000;
  double t_on_s = 0.1;
  double step_hold_s = 3.0;  ///< the step lasts until t_on + hold
  double sine_offset_V = 3500;
  double sine_amplitude_V = 1500;
  double sine_frequency_Hz = 0.2;
  double sine_duration_s = 10.0;
  double rate_Hz = 1000;
};

struct OpenLoopSummary {
  StepResponseMetrics step;
  double peak_current_A = 0;
  double sine_min_m = 0, sine_max_m = 0;
  EnergyAccount energy;
  double H_change_J = 0;
  double energy_balance_error = 0;  ///< |H(T)-H(0) - predicted| / int |V i| dt
  std::vector<SimPoint> points;
  PiecewiseLinear input;
};

OpenLoopSummary run_open_loop_demo(const model::ModelParams& params, const OpenLoopDemo& demo,
                                   const SimOptions& options = {});

}  // namespace hasel::sim
