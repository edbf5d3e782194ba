// Reads a recording written by RecordingWriter (read-only; works on a file whose writer was
// killed: SQLite replays the committed part of the WAL).
#pragma once

#include <cstdint>
#include <map>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "hasel/recording/attachments.hpp"
#include "hasel/recording/loss.hpp"
#include "hasel/recording/schema.hpp"
#include "hasel/recording/writer.hpp"

struct sqlite3;

namespace hasel::recording {

class RecordingReader {
 public:
  // Throws RecordingError naming the file if it is missing or not a hasel recording.
  explicit RecordingReader(const std::string& path);
  ~RecordingReader();
  RecordingReader(const RecordingReader&) = delete;
  RecordingReader& operator=(const RecordingReader&) = delete;

  const std::string& path() const { return path_; }
  std::map<std::string, std::string> meta() const;
  const std::vector<TopicSchema>& topics() const { return topics_; }
  const TopicSchema* topic(const std::string& name) const;  // nullptr if not recorded

  // Number of rows of a topic (optionally of one actuator, of one partition); 0 for unknown
  // topics. A partition filter on a recording without partition column (older files) matches
  // the "" partition only.
  int64_t count(const std::string& topic, std::optional<uint32_t> actuator = {},
                const std::optional<std::string>& partition = {}) const;
  std::vector<uint32_t> actuators(const std::string& topic) const;
  // The partitions a topic's samples were read in (sorted; {""} for older files).
  std::vector<std::string> partitions(const std::string& topic) const;

  // Numeric columns of a topic ordered by (sample_time_ns, seq): columns[i][row]. Unknown
  // column names throw RecordingError.
  std::vector<std::vector<double>> columns(const std::string& topic,
                                           const std::vector<std::string>& names,
                                           std::optional<uint32_t> actuator = {},
                                           const std::optional<std::string>& partition = {}) const;

  std::vector<RunConfigRow> run_configs() const;
  std::vector<StreamStats> losses() const;
  // The stored files (empty for recordings made before the table existed).
  std::vector<AttachedFile> files() const;

 private:
  std::string path_;
  sqlite3* db_ = nullptr;
  std::vector<TopicSchema> topics_;
  std::set<std::string> partitioned_tables_;  // tables with a partition column
  std::string where(const TopicSchema& t, std::optional<uint32_t> actuator,
                    const std::optional<std::string>& partition) const;
};

}  // namespace hasel::recording
