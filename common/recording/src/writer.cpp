#include "hasel/recording/writer.hpp"

#include <sqlite3.h>

#include <chrono>
#include <ctime>
#include <filesystem>
#include <utility>

#include "hasel/version.hpp"
#include "sqlite_util.hpp"

namespace hasel::recording {

using detail::check;
using detail::quote_ident;

namespace {

std::string json_string_array(const std::vector<std::string>& v) {
  std::string out = "[";
  for (size_t i = 0; i < v.size(); ++i) {
    if (i) out += ",";
    out += "\"";
    for (char c : v[i]) {
      if (c == '"' || c == '\\') out += '\\';
      out += c;
    }
    out += "\"";
  }
  return out + "]";
}

int64_t realtime_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

void bind_value(sqlite3_stmt* s, int i, const Value& v) {
  if (const auto* x = std::get_if<int64_t>(&v)) {
    sqlite3_bind_int64(s, i, *x);
  } else if (const auto* d = std::get_if<double>(&v)) {
    sqlite3_bind_double(s, i, *d);
  } else if (const auto* t = std::get_if<std::string>(&v)) {
    sqlite3_bind_text(s, i, t->data(), static_cast<int>(t->size()), SQLITE_TRANSIENT);
  } else {
    sqlite3_bind_null(s, i);
  }
}

}  // namespace

RecordingWriter::RecordingWriter(const std::string& path, std::vector<TopicSchema> topics,
                                 WriterOptions options)
    : path_(path), topics_(std::move(topics)), options_(options) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (fs::exists(path_, ec)) {
    if (!options_.overwrite) {
      throw RecordingError(path_ + ": file exists (choose another name or allow overwriting)");
    }
    for (const char* ext : {"", "-wal", "-shm"}) fs::remove(path_ + ext, ec);
  }
  const int rc =
      sqlite3_open_v2(path_.c_str(), &db_,
                      SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE | SQLITE_OPEN_NOMUTEX, nullptr);
  if (rc != SQLITE_OK) {
    const std::string msg = db_ ? sqlite3_errmsg(db_) : "out of memory";
    sqlite3_close(db_);
    db_ = nullptr;
    throw RecordingError(path_ + ": cannot create recording: " + msg);
  }
  try {
    exec("PRAGMA journal_mode=WAL");
    exec("PRAGMA synchronous=NORMAL");
    create_schema();
  } catch (...) {
    for (void* s : insert_) sqlite3_finalize(static_cast<sqlite3_stmt*>(s));
    sqlite3_finalize(static_cast<sqlite3_stmt*>(insert_config_));
    sqlite3_close(db_);
    db_ = nullptr;
    throw;
  }
  rows_per_topic_.assign(topics_.size(), 0);
}

RecordingWriter::~RecordingWriter() {
  try {
    close();
  } catch (...) {
  }
}

void RecordingWriter::exec(const std::string& sql) {
  char* err = nullptr;
  if (sqlite3_exec(db_, sql.c_str(), nullptr, nullptr, &err) != SQLITE_OK) {
    std::string msg = err ? err : "?";
    sqlite3_free(err);
    throw RecordingError(path_ + ": " + msg + " (in: " + sql.substr(0, 120) + ")");
  }
}

void RecordingWriter::create_schema() {
  exec("BEGIN");
  exec("CREATE TABLE meta(key TEXT PRIMARY KEY, value TEXT)");
  exec(
      "CREATE TABLE topics(topic TEXT PRIMARY KEY, type_name TEXT NOT NULL, "
      "sample_table TEXT NOT NULL UNIQUE, profile TEXT, layer TEXT, per_actuator INTEGER, "
      "samples INTEGER NOT NULL DEFAULT 0)");
  exec(
      "CREATE TABLE fields(topic TEXT NOT NULL, idx INTEGER NOT NULL, name TEXT NOT NULL, "
      "type TEXT NOT NULL, sql_type TEXT NOT NULL, c_type TEXT, unit TEXT, is_key INTEGER, "
      "enum_labels TEXT, PRIMARY KEY(topic, idx))");
  exec(
      "CREATE TABLE run_configs(id INTEGER PRIMARY KEY, origin TEXT NOT NULL, run_id TEXT, "
      "service TEXT, seq INTEGER, sample_time_ns INTEGER, rx_time_ns INTEGER, config_json TEXT)");
  exec(
      "CREATE TABLE losses(topic TEXT NOT NULL, instance TEXT NOT NULL, writer INTEGER NOT NULL, "
      "first_seq INTEGER, last_seq INTEGER, received INTEGER, lost INTEGER, gaps INTEGER, "
      "duplicates INTEGER, restarts INTEGER, late INTEGER, PRIMARY KEY(topic, instance, writer))");
  exec(
      "CREATE TABLE files(id INTEGER PRIMARY KEY, role TEXT NOT NULL, path TEXT NOT NULL, "
      "size INTEGER NOT NULL, content TEXT NOT NULL)");
  {
    detail::Stmt meta(db_, "INSERT INTO meta VALUES(?,?)", path_);
    const std::pair<std::string, std::string> kv[] = {
        {"format", kFormatName},
        {"format_version", std::to_string(kFormatVersion)},
        {"created_ns", std::to_string(realtime_ns())},
        {"sqlite_version", sqlite3_libversion()},
        {"hasel_version", hasel::version()},
    };
    for (const auto& [k, v] : kv) {
      sqlite3_bind_text(meta.s, 1, k.c_str(), -1, SQLITE_TRANSIENT);
      sqlite3_bind_text(meta.s, 2, v.c_str(), -1, SQLITE_TRANSIENT);
      meta.step(db_, path_);
      sqlite3_reset(meta.s);
    }
  }
  detail::Stmt topic(db_,
                     "INSERT INTO topics(topic,type_name,sample_table,profile,layer,per_actuator) "
                     "VALUES(?,?,?,?,?,?)",
                     path_);
  detail::Stmt field(db_, "INSERT INTO fields VALUES(?,?,?,?,?,?,?,?,?)", path_);
  for (const TopicSchema& t : topics_) {
    sqlite3_bind_text(topic.s, 1, t.topic.c_str(), -1, SQLITE_TRANSIENT);
    sqlite3_bind_text(topic.s, 2, t.type_name.c_str(), -1, SQLITE_TRANSIENT);
    sqlite3_bind_text(topic.s, 3, t.table.c_str(), -1, SQLITE_TRANSIENT);
    sqlite3_bind_text(topic.s, 4, t.profile.c_str(), -1, SQLITE_TRANSIENT);
    sqlite3_bind_text(topic.s, 5, t.layer.c_str(), -1, SQLITE_TRANSIENT);
    sqlite3_bind_int(topic.s, 6, t.per_actuator ? 1 : 0);
    topic.step(db_, path_);
    sqlite3_reset(topic.s);
    std::string cols = "id INTEGER PRIMARY KEY";
    std::string names, marks;
    for (size_t i = 0; i < t.fields.size(); ++i) {
      const FieldDef& f = t.fields[i];
      cols += ", " + quote_ident(f.name) + " " + std::string(sql_type(f.type));
      names += quote_ident(f.name) + ",";
      marks += "?,";
      sqlite3_bind_text(field.s, 1, t.topic.c_str(), -1, SQLITE_TRANSIENT);
      sqlite3_bind_int(field.s, 2, static_cast<int>(i));
      sqlite3_bind_text(field.s, 3, f.name.c_str(), -1, SQLITE_TRANSIENT);
      sqlite3_bind_text(field.s, 4, std::string(field_type_name(f.type)).c_str(), -1,
                        SQLITE_TRANSIENT);
      sqlite3_bind_text(field.s, 5, std::string(sql_type(f.type)).c_str(), -1, SQLITE_TRANSIENT);
      sqlite3_bind_text(field.s, 6, f.c_type.c_str(), -1, SQLITE_TRANSIENT);
      sqlite3_bind_text(field.s, 7, f.unit.c_str(), -1, SQLITE_TRANSIENT);
      sqlite3_bind_int(field.s, 8, f.key ? 1 : 0);
      if (f.enum_labels.empty()) {
        sqlite3_bind_null(field.s, 9);
      } else {
        sqlite3_bind_text(field.s, 9, json_string_array(f.enum_labels).c_str(), -1,
                          SQLITE_TRANSIENT);
      }
      field.step(db_, path_);
      sqlite3_reset(field.s);
    }
    cols += ", " + std::string(kWriterColumn) + " INTEGER, " + std::string(kRxTimeColumn) +
            " INTEGER, " + quote_ident(std::string(kPartitionColumn)) + " TEXT NOT NULL DEFAULT ''";
    exec("CREATE TABLE " + quote_ident(t.table) + "(" + cols + ")");
    const std::string sql = "INSERT INTO " + quote_ident(t.table) + "(" + names +
                            std::string(kWriterColumn) + "," + std::string(kRxTimeColumn) + "," +
                            quote_ident(std::string(kPartitionColumn)) + ") VALUES(" + marks +
                            "?,?,?)";
    sqlite3_stmt* s = nullptr;
    check(sqlite3_prepare_v2(db_, sql.c_str(), -1, &s, nullptr), db_, path_, "prepare " + sql);
    insert_.push_back(s);
  }
  exec("COMMIT");
  check(sqlite3_prepare_v2(db_,
                           "INSERT INTO run_configs(origin,run_id,service,seq,sample_time_ns,"
                           "rx_time_ns,config_json) VALUES(?,?,?,?,?,?,?)",
                           -1, reinterpret_cast<sqlite3_stmt**>(&insert_config_), nullptr),
        db_, path_, "prepare run_configs insert");
}

void RecordingWriter::set_meta(const std::string& key, const std::string& value) {
  if (!db_) throw RecordingError(path_ + ": recording is closed");
  detail::Stmt s(db_, "INSERT OR REPLACE INTO meta VALUES(?,?)", path_);
  sqlite3_bind_text(s.s, 1, key.c_str(), -1, SQLITE_TRANSIENT);
  sqlite3_bind_text(s.s, 2, value.c_str(), -1, SQLITE_TRANSIENT);
  s.step(db_, path_);
}

void RecordingWriter::add_file(const AttachedFile& f) {
  if (!db_) throw RecordingError(path_ + ": recording is closed");
  detail::Stmt s(db_, "INSERT INTO files(role,path,size,content) VALUES(?,?,?,?)", path_);
  sqlite3_bind_text(s.s, 1, f.role.c_str(), -1, SQLITE_TRANSIENT);
  sqlite3_bind_text(s.s, 2, f.path.c_str(), -1, SQLITE_TRANSIENT);
  sqlite3_bind_int64(s.s, 3, static_cast<int64_t>(f.content.size()));
  sqlite3_bind_text(s.s, 4, f.content.data(), static_cast<int>(f.content.size()), SQLITE_TRANSIENT);
  s.step(db_, path_);
}

void RecordingWriter::create_indexes() {
  exec("BEGIN");
  for (const TopicSchema& t : topics_) {
    const bool act = t.field_index("actuator_id") >= 0, time = t.field_index("sample_time_ns") >= 0;
    if (!time) continue;
    exec("CREATE INDEX IF NOT EXISTS " + quote_ident(t.table + "_by_time") + " ON " +
         quote_ident(t.table) + (act ? "(actuator_id, sample_time_ns)" : "(sample_time_ns)"));
  }
  exec("COMMIT");
}

void RecordingWriter::append(size_t topic_index, Row row, int64_t writer, int64_t rx_time_ns,
                             std::string partition) {
  if (topic_index >= topics_.size()) {
    throw RecordingError(path_ + ": topic index " + std::to_string(topic_index) + " out of range");
  }
  if (row.size() != topics_[topic_index].fields.size()) {
    throw RecordingError(path_ + ": " + topics_[topic_index].topic + ": row has " +
                         std::to_string(row.size()) + " values for " +
                         std::to_string(topics_[topic_index].fields.size()) + " fields");
  }
  if (pending() == 0) oldest_ = std::chrono::steady_clock::now();
  pending_.push_back({topic_index, writer, rx_time_ns, std::move(row), std::move(partition)});
}

void RecordingWriter::add_run_config(RunConfigRow row) {
  if (pending() == 0) oldest_ = std::chrono::steady_clock::now();
  pending_configs_.push_back(std::move(row));
}

void RecordingWriter::set_losses(std::vector<StreamStats> streams) {
  pending_losses_ = std::move(streams);
}

bool RecordingWriter::flush_due(std::chrono::steady_clock::time_point now) const {
  if (pending() == 0) return false;
  return pending() >= options_.batch_rows || now - oldest_ >= options_.batch_period;
}

size_t RecordingWriter::flush() {
  if (!db_) throw RecordingError(path_ + ": recording is closed");
  if (pending() == 0 && !pending_losses_) return 0;
  exec("BEGIN IMMEDIATE");
  std::vector<uint64_t> added(topics_.size(), 0);
  try {
    for (const Pending& p : pending_) {
      auto* s = static_cast<sqlite3_stmt*>(insert_[p.topic]);
      int i = 1;
      for (const Value& v : p.row) bind_value(s, i++, v);
      sqlite3_bind_int64(s, i++, p.writer);
      sqlite3_bind_int64(s, i++, p.rx);
      sqlite3_bind_text(s, i++, p.partition.data(), static_cast<int>(p.partition.size()),
                        SQLITE_TRANSIENT);
      const int rc = sqlite3_step(s);
      sqlite3_reset(s);
      if (rc != SQLITE_DONE) detail::fail(db_, path_, "insert into " + topics_[p.topic].table);
      ++added[p.topic];
    }
    auto* c = static_cast<sqlite3_stmt*>(insert_config_);
    for (const RunConfigRow& r : pending_configs_) {
      bind_value(c, 1, r.origin);
      bind_value(c, 2, r.run_id);
      bind_value(c, 3, r.service);
      sqlite3_bind_int64(c, 4, r.seq);
      sqlite3_bind_int64(c, 5, r.sample_time_ns);
      sqlite3_bind_int64(c, 6, r.rx_time_ns);
      bind_value(c, 7, r.config_json);
      const int rc = sqlite3_step(c);
      sqlite3_reset(c);
      if (rc != SQLITE_DONE) detail::fail(db_, path_, "insert into run_configs");
    }
    detail::Stmt count(db_, "UPDATE topics SET samples = samples + ? WHERE topic = ?", path_);
    for (size_t t = 0; t < topics_.size(); ++t) {
      if (!added[t]) continue;
      sqlite3_bind_int64(count.s, 1, static_cast<int64_t>(added[t]));
      sqlite3_bind_text(count.s, 2, topics_[t].topic.c_str(), -1, SQLITE_TRANSIENT);
      count.step(db_, path_);
      sqlite3_reset(count.s);
    }
    if (pending_losses_) {
      exec("DELETE FROM losses");
      detail::Stmt l(db_, "INSERT INTO losses VALUES(?,?,?,?,?,?,?,?,?,?,?)", path_);
      for (const StreamStats& s : *pending_losses_) {
        sqlite3_bind_text(l.s, 1, s.topic.c_str(), -1, SQLITE_TRANSIENT);
        sqlite3_bind_text(l.s, 2, s.key.c_str(), -1, SQLITE_TRANSIENT);
        sqlite3_bind_int64(l.s, 3, s.writer);
        const uint64_t v[] = {s.first_seq, s.last_seq,   s.received, s.lost,
                              s.gaps,      s.duplicates, s.restarts, s.late};
        for (int k = 0; k < 8; ++k) sqlite3_bind_int64(l.s, 4 + k, static_cast<int64_t>(v[k]));
        l.step(db_, path_);
        sqlite3_reset(l.s);
      }
    }
    exec("COMMIT");
  } catch (...) {
    sqlite3_exec(db_, "ROLLBACK", nullptr, nullptr, nullptr);
    throw;
  }
  const size_t n = pending_.size();
  for (size_t t = 0; t < topics_.size(); ++t) rows_per_topic_[t] += added[t];
  rows_written_ += n;
  ++batches_;
  pending_.clear();
  pending_configs_.clear();
  pending_losses_.reset();
  return n;
}

void RecordingWriter::close() {
  if (!db_) return;
  try {
    flush();
    create_indexes();
    set_meta("closed_ns", std::to_string(realtime_ns()));
    set_meta("clean_shutdown", "1");
    // Everything into the main file, then out of WAL mode: no -wal / -shm beside a closed
    // recording, and readers (read-only) need none either.
    check(sqlite3_wal_checkpoint_v2(db_, nullptr, SQLITE_CHECKPOINT_TRUNCATE, nullptr, nullptr),
          db_, path_, "WAL checkpoint");
    exec("PRAGMA journal_mode=DELETE");
  } catch (...) {
    for (void* s : insert_) sqlite3_finalize(static_cast<sqlite3_stmt*>(s));
    sqlite3_finalize(static_cast<sqlite3_stmt*>(insert_config_));
    sqlite3_close(db_);
    db_ = nullptr;
    throw;
  }
  for (void* s : insert_) sqlite3_finalize(static_cast<sqlite3_stmt*>(s));
  insert_.clear();
  sqlite3_finalize(static_cast<sqlite3_stmt*>(insert_config_));
  insert_config_ = nullptr;
  sqlite3_close(db_);
  db_ = nullptr;
}

}  // namespace hasel::recording
