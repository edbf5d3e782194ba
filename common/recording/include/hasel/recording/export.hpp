// Recording -> experiment CSV (hasel::io::Experiment), aligned on the Measurement stream of
// one actuator. See services/recorder/README.md ("Export") for the column sources.
#pragma once

#include <cstdint>
#include <optional>
#include <string>

#include "hasel/io/experiment_csv.hpp"

namespace hasel::recording {

struct ExportOptions {
  std::optional<uint32_t> actuator;  // required when the recording holds several
  std::optional<double> dac_gain;    // V per DAC volt; else looked up in the run configs
};

struct ExportResult {
  io::Experiment experiment;
  uint32_t actuator = 0;
  std::string v_source;        // which stream v_V came from
  size_t dropped_leading = 0;  // Measurement rows before the first v_V sample (not exported)
};

// Throws RecordingError naming the file on a missing/invalid recording, no Measurement
// samples, an ambiguous actuator or no voltage source.
ExportResult export_experiment(const std::string& recording_path, const ExportOptions& options = {});

}  // namespace hasel::recording
