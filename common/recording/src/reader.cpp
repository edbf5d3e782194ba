#include "hasel/recording/reader.hpp"

#include <sqlite3.h>

#include <cstdlib>
#include <filesystem>
#include <limits>
#include <nlohmann/json.hpp>

#include "sqlite_util.hpp"

namespace hasel::recording {

using detail::quote_ident;
using detail::Stmt;

RecordingReader::RecordingReader(const std::string& path) : path_(path) {
  if (!std::filesystem::exists(path_)) throw RecordingError(path_ + ": no such recording");
  if (sqlite3_open_v2(path_.c_str(), &db_, SQLITE_OPEN_READONLY | SQLITE_OPEN_NOMUTEX, nullptr) !=
      SQLITE_OK) {
    const std::string msg = db_ ? sqlite3_errmsg(db_) : "out of memory";
    sqlite3_close(db_);
    db_ = nullptr;
    throw RecordingError(path_ + ": cannot open: " + msg);
  }
  sqlite3_busy_timeout(db_, 2000);
  try {
    std::string format;
    {
      Stmt s(db_, "SELECT value FROM meta WHERE key='format'", path_);
      if (s.step(db_, path_)) format = s.text(0);
    }
    if (format != kFormatName) throw RecordingError(path_ + ": not a hasel recording");
    {
      // A newer (or garbled) layout is refused rather than read as if it were this one.
      std::string version;
      Stmt s(db_, "SELECT value FROM meta WHERE key='format_version'", path_);
      if (s.step(db_, path_)) version = s.text(0);
      char* end = nullptr;
      const long v = std::strtol(version.c_str(), &end, 10);
      if (version.empty() || *end != '\0' || v < 1 || v > kFormatVersion) {
        throw RecordingError(path_ + ": meta key 'format_version': '" + version +
                             "' is not a version this build reads (1.." +
                             std::to_string(kFormatVersion) + ")");
      }
    }
    Stmt t(db_,
           "SELECT topic,type_name,sample_table,profile,layer,per_actuator FROM topics "
           "ORDER BY rowid",
           path_);
    while (t.step(db_, path_)) {
      TopicSchema ts;
      ts.topic = t.text(0);
      ts.type_name = t.text(1);
      ts.table = t.text(2);
      ts.profile = t.text(3);
      ts.layer = t.text(4);
      ts.per_actuator = t.i64(5) != 0;
      topics_.push_back(std::move(ts));
    }
    Stmt f(db_,
           "SELECT topic,name,type,c_type,unit,is_key,enum_labels FROM fields ORDER BY topic, idx",
           path_);
    while (f.step(db_, path_)) {
      const std::string topic = f.text(0);
      for (TopicSchema& ts : topics_) {
        if (ts.topic != topic) continue;
        FieldDef d;
        d.name = f.text(1);
        d.type = field_type_from_name(f.text(2));
        d.c_type = f.text(3);
        d.unit = f.text(4);
        d.key = f.i64(5) != 0;
        if (!f.null(6)) {
          for (const auto& l : nlohmann::json::parse(f.text(6))) d.enum_labels.push_back(l);
        }
        ts.fields.push_back(std::move(d));
      }
    }
    for (const TopicSchema& ts : topics_) {
      Stmt c(db_, "SELECT name FROM pragma_table_info(?)", path_);
      sqlite3_bind_text(c.s, 1, ts.table.c_str(), -1, SQLITE_TRANSIENT);
      while (c.step(db_, path_)) {
        if (c.text(0) == kPartitionColumn) partitioned_tables_.insert(ts.table);
      }
    }
  } catch (const RecordingError& e) {
    sqlite3_close(db_);
    db_ = nullptr;
    const std::string what = e.what();
    if (what.rfind(path_, 0) == 0) throw;
    throw RecordingError(path_ + ": " + what);
  } catch (const std::exception& e) {
    sqlite3_close(db_);
    db_ = nullptr;
    throw RecordingError(path_ + ": not a hasel recording (" + e.what() + ")");
  }
}

RecordingReader::~RecordingReader() { sqlite3_close(db_); }

std::map<std::string, std::string> RecordingReader::meta() const {
  std::map<std::string, std::string> out;
  Stmt s(db_, "SELECT key, value FROM meta", path_);
  while (s.step(db_, path_)) out[s.text(0)] = s.text(1);
  return out;
}

const TopicSchema* RecordingReader::topic(const std::string& name) const {
  for (const TopicSchema& t : topics_) {
    if (t.topic == name) return &t;
  }
  return nullptr;
}

std::string RecordingReader::where(const TopicSchema& t, std::optional<uint32_t> actuator,
                                   const std::optional<std::string>& partition) const {
  std::vector<std::string> c;
  if (actuator) c.push_back("actuator_id = " + std::to_string(*actuator));
  if (partition) {
    if (partitioned_tables_.count(t.table)) {
      std::string lit = "'";
      for (char ch : *partition) lit += ch == '\'' ? std::string("''") : std::string(1, ch);
      c.push_back(quote_ident(std::string(kPartitionColumn)) + " = " + lit + "'");
    } else if (!partition->empty()) {
      c.push_back("0");  // an older file holds the default partition only
    }
  }
  std::string out;
  for (const auto& x : c) out += (out.empty() ? " WHERE " : " AND ") + x;
  return out;
}

int64_t RecordingReader::count(const std::string& topic, std::optional<uint32_t> actuator,
                               const std::optional<std::string>& partition) const {
  const TopicSchema* t = this->topic(topic);
  if (!t) return 0;
  Stmt s(db_, "SELECT COUNT(*) FROM " + quote_ident(t->table) + where(*t, actuator, partition),
         path_);
  return s.step(db_, path_) ? s.i64(0) : 0;
}

std::vector<std::string> RecordingReader::partitions(const std::string& topic) const {
  const TopicSchema* t = this->topic(topic);
  if (!t) return {};
  if (!partitioned_tables_.count(t->table)) return {""};
  std::vector<std::string> out;
  Stmt s(db_,
         "SELECT DISTINCT " + quote_ident(std::string(kPartitionColumn)) + " FROM " +
             quote_ident(t->table) + " ORDER BY 1",
         path_);
  while (s.step(db_, path_)) out.push_back(s.text(0));
  return out;
}

std::vector<uint32_t> RecordingReader::actuators(const std::string& topic) const {
  const TopicSchema* t = this->topic(topic);
  std::vector<uint32_t> out;
  if (!t || t->field_index("actuator_id") < 0) return out;
  Stmt s(db_, "SELECT DISTINCT actuator_id FROM " + quote_ident(t->table) + " ORDER BY 1", path_);
  while (s.step(db_, path_)) out.push_back(static_cast<uint32_t>(s.i64(0)));
  return out;
}

std::vector<std::vector<double>> RecordingReader::columns(
    const std::string& topic, const std::vector<std::string>& names,
    std::optional<uint32_t> actuator, const std::optional<std::string>& partition) const {
  const TopicSchema* t = this->topic(topic);
  if (!t) throw RecordingError(path_ + ": topic " + topic + " not recorded");
  std::string sql = "SELECT ";
  for (size_t i = 0; i < names.size(); ++i) {
    if (t->field_index(names[i]) < 0 && names[i] != kWriterColumn && names[i] != kRxTimeColumn) {
      throw RecordingError(path_ + ": topic " + topic + " has no field " + names[i]);
    }
    sql += (i ? "," : "") + quote_ident(names[i]);
  }
  sql += " FROM " + quote_ident(t->table) + where(*t, actuator, partition);
  sql += " ORDER BY sample_time_ns, seq, id";
  Stmt s(db_, sql, path_);
  std::vector<std::vector<double>> out(names.size());
  std::vector<bool> real(names.size(), false);
  for (size_t i = 0; i < names.size(); ++i) {
    const int f = t->field_index(names[i]);
    real[i] = f >= 0 && t->fields[static_cast<size_t>(f)].type == FieldType::kReal;
  }
  while (s.step(db_, path_)) {
    for (size_t i = 0; i < names.size(); ++i) {
      const int type = sqlite3_column_type(s.s, static_cast<int>(i));
      if (type == SQLITE_NULL && real[i]) {
        // How the writer stores NaN (sqlite3_bind_double turns NaN into NULL).
        out[i].push_back(std::numeric_limits<double>::quiet_NaN());
        continue;
      }
      if (type != SQLITE_INTEGER && type != SQLITE_FLOAT) {
        // SQLite would read a NULL or text cell as 0: an error instead, named.
        throw RecordingError(path_ + ": table " + t->table + ", column " + names[i] + ", row " +
                             std::to_string(out[i].size() + 1) + ": " +
                             (type == SQLITE_NULL   ? "NULL"
                              : type == SQLITE_TEXT ? "text"
                                                    : "blob") +
                             " cell where a number belongs");
      }
      out[i].push_back(s.real(static_cast<int>(i)));
    }
  }
  return out;
}

std::vector<RunConfigRow> RecordingReader::run_configs() const {
  std::vector<RunConfigRow> out;
  Stmt s(db_,
         "SELECT origin,run_id,service,seq,sample_time_ns,rx_time_ns,config_json "
         "FROM run_configs ORDER BY id",
         path_);
  while (s.step(db_, path_)) {
    out.push_back({s.text(0), s.text(1), s.text(2), s.i64(3), s.i64(4), s.i64(5), s.text(6)});
  }
  return out;
}

std::vector<AttachedFile> RecordingReader::files() const {
  std::vector<AttachedFile> out;
  {
    Stmt c(db_, "SELECT count(*) FROM sqlite_master WHERE type='table' AND name='files'", path_);
    if (!c.step(db_, path_) || c.i64(0) == 0) return out;
  }
  Stmt s(db_, "SELECT role,path,content FROM files ORDER BY id", path_);
  while (s.step(db_, path_)) out.push_back({s.text(0), s.text(1), s.text(2)});
  return out;
}

std::vector<StreamStats> RecordingReader::losses() const {
  std::vector<StreamStats> out;
  // `late` came with the out-of-order accounting; older recordings read it as 0.
  bool has_late = false;
  {
    Stmt c(db_, "SELECT name FROM pragma_table_info('losses')", path_);
    while (c.step(db_, path_)) has_late |= c.text(0) == "late";
  }
  Stmt s(
      db_,
      std::string("SELECT topic,writer,instance,first_seq,last_seq,received,lost,gaps,duplicates,"
                  "restarts,") +
          (has_late ? "late" : "0") + " FROM losses ORDER BY topic, instance, writer",
      path_);
  while (s.step(db_, path_)) {
    StreamStats st;
    st.topic = s.text(0);
    st.writer = s.i64(1);
    st.key = s.text(2);
    st.first_seq = static_cast<uint64_t>(s.i64(3));
    st.last_seq = static_cast<uint64_t>(s.i64(4));
    st.received = static_cast<uint64_t>(s.i64(5));
    st.lost = static_cast<uint64_t>(s.i64(6));
    st.gaps = static_cast<uint64_t>(s.i64(7));
    st.duplicates = static_cast<uint64_t>(s.i64(8));
    st.restarts = static_cast<uint64_t>(s.i64(9));
    st.late = static_cast<uint64_t>(s.i64(10));
    out.push_back(std::move(st));
  }
  return out;
}

}  // namespace hasel::recording
