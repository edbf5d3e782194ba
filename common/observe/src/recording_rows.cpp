#include "hasel/observe/recording_rows.hpp"

#include <sqlite3.h>

#include <algorithm>
#include <cstring>
#include <memory>
#include <tuple>

#include "hasel/dds/topics.hpp"
#include "hasel/recording/reader.hpp"
#include "hasel/recording/rig_topics.hpp"

namespace hasel::observe {

namespace {

std::string quote(const std::string& s) {
  std::string out = "\"";
  for (char c : s) out += c == '"' ? std::string("\"\"") : std::string(1, c);
  return out + "\"";
}

struct Db {
  explicit Db(const std::string& path) {
    if (sqlite3_open_v2(path.c_str(), &db, SQLITE_OPEN_READONLY, nullptr) != SQLITE_OK) {
      const std::string msg = db ? sqlite3_errmsg(db) : "out of memory";
      sqlite3_close(db);
      throw recording::RecordingError(path + ": cannot open: " + msg);
    }
  }
  ~Db() { sqlite3_close(db); }
  sqlite3* db = nullptr;
};

}  // namespace

std::vector<RecordedSample> read_recorded_samples(const std::string& path,
                                                  const std::vector<std::size_t>& topics) {
  const recording::RecordingReader reader(path);  // validates the file and its schema
  Db db(path);
  std::vector<RecordedSample> out;
  for (std::size_t t : topics) {
    if (t >= std::size(dds::kAllTopics))
      throw recording::RecordingError("topic index " + std::to_string(t) + " out of range");
    const recording::TopicSchema* schema = reader.topic(std::string(dds::kAllTopics[t].name));
    if (schema == nullptr) continue;
    const recording::TopicSchema& rig = recording::rig_topic_schemas()[t];
    if (schema->fields.size() != rig.fields.size())
      throw recording::RecordingError(
          path + ": topic " + schema->topic + " has " + std::to_string(schema->fields.size()) +
          " fields, this build's IDL has " + std::to_string(rig.fields.size()));
    std::string cols;
    for (const auto& f : rig.fields) cols += quote(f.name) + ",";
    const std::string base = "SELECT " + cols + std::string(recording::kRxTimeColumn);
    const std::string from = " FROM " + quote(schema->table);
    sqlite3_stmt* st = nullptr;
    bool has_partition = true;
    std::string sql = base + "," + quote(std::string(recording::kPartitionColumn)) + from;
    if (sqlite3_prepare_v2(db.db, sql.c_str(), -1, &st, nullptr) != SQLITE_OK) {
      has_partition = false;  // a recording from before the partition column
      sql = base + from;
      if (sqlite3_prepare_v2(db.db, sql.c_str(), -1, &st, nullptr) != SQLITE_OK)
        throw recording::RecordingError(path + ": " + sqlite3_errmsg(db.db) + " in: " + sql);
    }
    std::unique_ptr<sqlite3_stmt, int (*)(sqlite3_stmt*)> guard(st, sqlite3_finalize);
    const int n = static_cast<int>(rig.fields.size());
    recording::Row row(rig.fields.size());
    int rc;
    while ((rc = sqlite3_step(st)) == SQLITE_ROW) {
      for (int k = 0; k < n; ++k) {
        switch (sqlite3_column_type(st, k)) {
          case SQLITE_INTEGER:
            row[k] = static_cast<int64_t>(sqlite3_column_int64(st, k));
            break;
          case SQLITE_FLOAT:
            row[k] = sqlite3_column_double(st, k);
            break;
          case SQLITE_TEXT:
            row[k] = std::string(reinterpret_cast<const char*>(sqlite3_column_text(st, k)),
                                 static_cast<std::size_t>(sqlite3_column_bytes(st, k)));
            break;
          default:
            row[k] = std::monostate{};
        }
      }
      RecordedSample s;
      s.topic = t;
      s.rx_time_ns = sqlite3_column_int64(st, n);
      if (has_partition && sqlite3_column_type(st, n + 1) == SQLITE_TEXT)
        s.partition = reinterpret_cast<const char*>(sqlite3_column_text(st, n + 1));
      s.bytes.resize(dds::kAllTopics[t].sample_size);
      recording::decode_rig_row(t, row, s.bytes.data());
      std::memcpy(&s.sample_time_ns, s.bytes.data() + 8, sizeof s.sample_time_ns);  // after seq
      out.push_back(std::move(s));
    }
    if (rc != SQLITE_DONE) throw recording::RecordingError(path + ": " + sqlite3_errmsg(db.db));
  }
  std::stable_sort(out.begin(), out.end(), [](const RecordedSample& a, const RecordedSample& b) {
    return std::tie(a.rx_time_ns, a.topic, a.sample_time_ns) <
           std::tie(b.rx_time_ns, b.topic, b.sample_time_ns);
  });
  return out;
}

}  // namespace hasel::observe
