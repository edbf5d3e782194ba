// Synthetic experiments from known coefficients, for tests and the benchmark.
//
// The truth is simulated with the project's full model (common/sim: CVODE, three states with
// the electrical port and its resistance r, contact stops), then sampled and given sensor
// noise. Identification then fits the quasi-static reduced model (quasi_static.hpp), so the
// test also covers the r C -> 0 reduction.
#pragma once

#include <random>
#include <vector>

#include "hasel/io/experiment_csv.hpp"
#include "hasel/model/params.hpp"

namespace hasel::identify {

struct SyntheticOptions {
  double rate_Hz = 500.0;
  double q_noise_m = 1e-6;   ///< laser noise (standard deviation)
  double i_noise_A = 10e-6;  ///< current monitor noise: 0.5 % of a 2 mA full scale
  /// Voltage monitor noise. Default 0: the measured voltage is the simulation's input, so its
  /// noise acts as unmodelled process noise (errors in variables) that biases the estimates;
  /// 2 V rms already moves the damping coefficients by ~2-3 standard errors.
  double v_noise_V = 0.0;
  double ramp_s = 0.03;  ///< rise/fall time of the voltage edges (amplifier slew)
  unsigned seed = 42;
};

/// One record: 0 V, ramp to `volts`, hold, back to 0, then a second level at 0.6 `volts`
/// (two equilibria and four transients per record), 2 s. Meta carries load_mass_kg.
io::Experiment synthetic_experiment(const model::ModelParams& truth, double mass_kg, double volts,
                                    const SyntheticOptions& opt, std::mt19937& rng);

/// The paper's design (Section IV-B): m = 150, 200, 250 g x V = 4, 5, 6 kV.
std::vector<io::Experiment> paper_design(const model::ModelParams& truth,
                                         const SyntheticOptions& opt = {});

/// The truth used by tests and benchmark: the default rig (model_file.cpp) with a non-zero
/// horizontal rest-length slope, so that every coefficient of eq. (33) is non-zero.
model::ModelParams synthetic_truth();

}  // namespace hasel::identify
