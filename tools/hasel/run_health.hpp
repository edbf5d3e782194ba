// The recording's part of a run's health verdict (hasel/deploy/health.hpp), shared by
// `hasel rig` and `hasel launch`: the losses of each topic, the topics the run's services
// write that must have rows, and the tracking error, judged only where the run has a
// reference (a reference generator playing the scenario), with the scenario's own metrics
// settings (settle windows, tracking start) and its reference's segments.
#pragma once

#include <optional>
#include <set>
#include <string>
#include <vector>

#include "hasel/deploy/health.hpp"
#include "hasel/io/experiment_csv.hpp"
#include "hasel/recording/loss.hpp"
#include "hasel/recording/schema.hpp"

namespace hasel::cli {

/// The topics a service program writes all through a run (status and control streams), so a
/// recording of the run should hold rows of each; {} for a program it does not know.
std::vector<std::string> topics_written_by(const std::string& program);

/// Per topic, summed over its streams: the gaps, and for the topics of `head_counts` the head
/// (samples before the first recorded one: the recorder starts before the loop, so they were
/// written and not recorded).
std::vector<deploy::TopicLoss> topic_losses(const std::vector<recording::StreamStats>& streams,
                                            const std::set<std::string>& head_counts);

/// The topics whose head counts as lost: the streams (profiles control_stream and lockstep:
/// volatile, every sample is data). A status, config or e-stop writer keeps its latest
/// samples for a late joiner (transient-local): its earlier states before the recorder matched
/// were superseded, not lost; their gaps count.
std::set<std::string> streamed_topics(const std::vector<recording::TopicSchema>& topics);

/// The rows where the loop ran: those with a command (v_cmd_V) and a reference (q_ref_m), where
/// the export has the column. A real-time export begins with the first Measurement, and the
/// controller's first command and the reference generator's first sample can come rows later
/// (a stream that has not begun is NaN in the export): such a row has no tracking to judge. A
/// non-finite stroke in a row with a command is kept (and fails the check).
io::Experiment rows_with_command(const io::Experiment& e);

struct RecordingScope {
  std::string db;                            ///< the recording
  std::optional<std::string> partition;      ///< the rig's device partition (a shadow's beside it)
  bool reference = true;                     ///< the run has a reference generator
  std::string scenario;                      ///< its scenario file ("" = none known: segments
                                             ///< from the recorded q_ref_m, default settings)
  std::vector<std::string> expected_topics;  ///< topics_written_by() of the run's services
};

/// Adds the recording's checks: losses per topic, then, where the run has a reference, one
/// tracking check per actuator over rows_with_command() (a recording without q_ref_m then
/// fails, and so does one with no row holding both a command and a reference). A recording that
/// cannot be read or exported is a missing figure.
void judge_recording(deploy::Verdict& v, const RecordingScope& scope,
                     const deploy::HealthThresholds& t, const std::string& who = "recorder");

}  // namespace hasel::cli
