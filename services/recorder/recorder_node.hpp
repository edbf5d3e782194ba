// The recorder's logic without DDS: configuration, and a node that turns raw rig samples into
// recording rows, counts losses, batches the writes and formats status/exit reports. The DDS
// side (recorder_dds.hpp) only takes samples and hands them to on_sample().
#pragma once

#include <chrono>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "hasel/recording/loss.hpp"
#include "hasel/recording/segments.hpp"
#include "hasel/recording/writer.hpp"

namespace hasel::recorder {

class ConfigError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct RecorderConfig {
  std::string output = "recording.db";
  bool overwrite = false;
  // The output exists (a recorder of this run died): continue the run in its next segment
  // (hasel/recording/segments.hpp) instead of refusing the name. Refused when the last segment
  // was closed cleanly, and together with overwrite.
  bool continue_run = false;
  uint32_t domain = 0;
  std::string tag;                             // Discovery/Tag ("" = none)
  std::vector<std::string> partitions{"sim"};  // for device and simulation topics
  std::string service_name = "recorder";       // Heartbeat key
  int batch_ms = 50;
  int batch_rows = 2000;
  int heartbeat_ms = 1000;
  int status_ms = 1000;                       // 0: no periodic status line
  double duration_s = 0;                      // 0: until SIGINT/SIGTERM
  std::vector<std::string> run_config_files;  // stored in run_configs (origin "file:<path>")
  // Stored in the table `files` with the files they name (scenario, controller, model); the
  // run-config files are stored there too.
  std::vector<std::string> attach_files;
};

// Applies the keys of a JSON object (same names as the fields above) on top of `cfg`.
// Unknown keys and wrong types throw ConfigError "<source>: key '<k>': ...".
void apply_config_json(RecorderConfig& cfg, const nlohmann::json& j, const std::string& source);
// Reads a JSON config file; errors name the file (and the key).
RecorderConfig load_config_file(const std::string& path, RecorderConfig base = {});
// Throws ConfigError on values out of range (source names where they came from).
void validate(const RecorderConfig& cfg, const std::string& source);

class RecorderNode {
 public:
  using Clock = std::chrono::steady_clock;

  // Creates the recording (throws RecordingError naming the file) and stores the run-config
  // files (ConfigError naming a missing/invalid one).
  explicit RecorderNode(const RecorderConfig& cfg, Clock::time_point now = Clock::now());

  // One rig sample (raw struct of topic `topic_index`, order of kAllTopics), read in DDS
  // partition `partition` ("" = the default partition).
  void on_sample(size_t topic_index, const void* sample, int64_t writer, int64_t rx_time_ns,
                 const std::string& partition = {});

  // Writes a batch when one is due; true if it did.
  bool maybe_flush(Clock::time_point now = Clock::now());
  // A status line every status_ms (nullopt when not due or disabled).
  std::optional<std::string> maybe_status(Clock::time_point now = Clock::now());
  std::string status_line(Clock::time_point now = Clock::now()) const;
  // Loss table and totals, printed at exit.
  std::string final_report(Clock::time_point now = Clock::now()) const;
  void close();  // final flush (with losses), clean_shutdown meta

  const recording::LossCounter& losses() const { return losses_; }
  const recording::RecordingWriter& writer() const { return writer_; }
  /// The file being written (the output, or the segment continuing it) and its index.
  const std::string& path() const { return segment_.path; }
  int segment() const { return segment_.index; }
  uint64_t received() const { return losses_.total_received(); }
  const RecorderConfig& config() const { return cfg_; }

 private:
  void flush();

  RecorderConfig cfg_;
  recording::NextSegment segment_;  // before writer_: its path
  recording::RecordingWriter writer_;
  recording::LossCounter losses_;
  Clock::time_point start_, last_status_;
  uint64_t received_at_last_status_ = 0;
  std::optional<size_t> run_config_topic_;
  int run_id_field_ = -1, service_field_ = -1, json_field_ = -1, seq_field_ = 0, time_field_ = 1;
  bool closed_ = false;
};

}  // namespace hasel::recorder
