// Recording -> experiment CSV (hasel::io::Experiment), aligned on the Measurement stream of
// one actuator. See services/recorder/README.md ("Export") for the column sources.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "hasel/io/experiment_csv.hpp"

namespace hasel::recording {

struct ExportOptions {
  std::optional<uint32_t> actuator;  // required when the recording holds several
  std::optional<double> dac_gain;    // V per DAC volt; else looked up in the run configs
  // The rig's device/simulation partition (SimTruth, DacCommand); default: the only one
  // recorded besides `shadow` (an error if there are several).
  std::optional<std::string> partition;
  // Side by side: the shadow twin's partition. Adds its SimTruth as q_sim_m, i_sim_A,
  // v_sim_V, Q_sim_C, aligned on the Measurement's sample time (nearest previous).
  std::optional<std::string> shadow;
};

struct ExportResult {
  io::Experiment experiment;
  uint32_t actuator = 0;
  std::string v_source;        // which stream v_V came from
  std::string partition;       // the rig partition used for SimTruth / DacCommand
  size_t dropped_leading = 0;  // Measurement rows before the first v_V sample (not exported)
  // E.g. a recording not closed cleanly (no clean_shutdown in meta), with the range recovered.
  std::vector<std::string> warnings;
};

// Throws RecordingError naming the file on a missing/invalid recording, no Measurement
// samples, an ambiguous actuator or partition, no voltage source, or (with `shadow`) no
// shadow SimTruth.
ExportResult export_experiment(const std::string& recording_path,
                               const ExportOptions& options = {});

}  // namespace hasel::recording
