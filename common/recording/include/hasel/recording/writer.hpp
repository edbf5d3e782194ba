// Writes a recording (SQLite, WAL mode while recording, synchronous=NORMAL; a closed one is in
// rollback-journal mode with nothing beside it). See services/recorder/README.md
// for the schema. Rows are buffered and written in batches, one transaction each, so a
// process killed at any moment leaves every committed batch readable.
#pragma once

#include <chrono>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "hasel/recording/attachments.hpp"
#include "hasel/recording/loss.hpp"
#include "hasel/recording/schema.hpp"

struct sqlite3;

namespace hasel::recording {

inline constexpr int kFormatVersion = 1;
inline constexpr const char* kFormatName = "hasel-recording";

struct RunConfigRow {
  std::string origin;  // "dds" (a RunConfig sample) or "file:<path>" (recorder option)
  std::string run_id;
  std::string service;
  int64_t seq = 0;
  int64_t sample_time_ns = 0;
  int64_t rx_time_ns = 0;
  std::string config_json;
};

struct WriterOptions {
  bool overwrite = false;                      // replace an existing file (else: error naming it)
  size_t batch_rows = 2000;                    // flush_due() once this many rows are pending ...
  std::chrono::milliseconds batch_period{50};  // ... or the oldest pending row is this old
};

class RecordingWriter {
 public:
  RecordingWriter(const std::string& path, std::vector<TopicSchema> topics,
                  WriterOptions options = {});
  ~RecordingWriter();  // close() unless already closed; never throws
  RecordingWriter(const RecordingWriter&) = delete;
  RecordingWriter& operator=(const RecordingWriter&) = delete;

  const std::string& path() const { return path_; }
  const std::vector<TopicSchema>& topics() const { return topics_; }

  // Written at once, in its own transaction.
  void set_meta(const std::string& key, const std::string& value);

  // Stores a file's contents (table `files`), at once.
  void add_file(const AttachedFile& file);

  // Buffered until the next flush(). partition: the DDS partition it was read in ("" = default).
  void append(size_t topic_index, Row row, int64_t writer, int64_t rx_time_ns,
              std::string partition = {});
  void add_run_config(RunConfigRow row);
  // The loss table is rewritten with the next flush (so it is as fresh as the last batch).
  void set_losses(std::vector<StreamStats> streams);

  size_t pending() const { return pending_.size() + pending_configs_.size(); }
  bool flush_due(
      std::chrono::steady_clock::time_point now = std::chrono::steady_clock::now()) const;
  // Writes everything pending in ONE transaction; returns the number of sample rows.
  size_t flush();
  // flush(), the (actuator_id, sample_time_ns) indexes, "clean_shutdown" meta, WAL checkpoint
  // and journal_mode=DELETE (no -wal/-shm left), close. Further calls are no-ops.
  void close();

  uint64_t rows_written() const { return rows_written_; }
  uint64_t batches_written() const { return batches_; }
  const std::vector<uint64_t>& rows_per_topic() const { return rows_per_topic_; }

 private:
  struct Pending {
    size_t topic;
    int64_t writer, rx;
    Row row;
    std::string partition;
  };
  void exec(const std::string& sql);
  void create_schema();
  void create_indexes();

  std::string path_;
  std::vector<TopicSchema> topics_;
  WriterOptions options_;
  sqlite3* db_ = nullptr;
  std::vector<void*> insert_;  // sqlite3_stmt* per topic
  void* insert_config_ = nullptr;
  std::vector<Pending> pending_;
  std::vector<RunConfigRow> pending_configs_;
  std::optional<std::vector<StreamStats>> pending_losses_;
  std::chrono::steady_clock::time_point oldest_{};
  std::vector<uint64_t> rows_per_topic_;
  uint64_t rows_written_ = 0, batches_ = 0;
};

}  // namespace hasel::recording
