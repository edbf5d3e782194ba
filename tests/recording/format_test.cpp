// Recording format without DDS: schema, writer/reader round trip, loss counting, and a
// recording that survives kill -9 of its writer.
#include <signal.h>
#include <sqlite3.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <fstream>

#include "hasel/recording/loss.hpp"
#include "hasel/recording/reader.hpp"
#include "hasel/recording/rig_topics.hpp"
#include "hasel/recording/writer.hpp"
#include "test_support.hpp"

namespace hasel::recording {
namespace {

using test::temp_dir;

TopicSchema small_schema() {
  TopicSchema t;
  t.topic = "test/stream";
  t.type_name = "test::Stream";
  t.table = table_name_for(t.topic);
  t.profile = "control_stream";
  t.layer = "engineering";
  t.per_actuator = true;
  t.fields = {{"seq", FieldType::kUInt, "uint64", "", false, {}},
              {"sample_time_ns", FieldType::kInt, "int64", "ns", false, {}},
              {"actuator_id", FieldType::kUInt, "uint32", "", true, {}},
              {"q_m", FieldType::kReal, "double", "m", false, {}},
              {"mode", FieldType::kEnum, "enum", "", false, {"OFF", "ON"}},
              {"note", FieldType::kText, "char[64]", "", false, {}}};
  return t;
}

void write_file(const std::filesystem::path& p, const std::string& text) {
  std::ofstream(p) << text;
}

int64_t sql_count(const std::string& db, const std::string& sql) {
  sqlite3* h = nullptr;
  EXPECT_EQ(sqlite3_open_v2(db.c_str(), &h, SQLITE_OPEN_READONLY, nullptr), SQLITE_OK);
  sqlite3_stmt* s = nullptr;
  EXPECT_EQ(sqlite3_prepare_v2(h, sql.c_str(), -1, &s, nullptr), SQLITE_OK) << sqlite3_errmsg(h);
  int64_t n = -1;
  if (sqlite3_step(s) == SQLITE_ROW) n = sqlite3_column_int64(s, 0);
  sqlite3_finalize(s);
  sqlite3_close(h);
  return n;
}

TEST(Schema, NamesAndUnits) {
  EXPECT_EQ(table_name_for("hasel/eng/measurement"), "eng_measurement");
  EXPECT_EQ(table_name_for("hasel/sim/truth"), "sim_truth");
  EXPECT_EQ(unit_from_name("q_m"), "m");
  EXPECT_EQ(unit_from_name("dq_ref_mps"), "m/s");
  EXPECT_EQ(unit_from_name("ddq_ref_mps2"), "m/s^2");
  EXPECT_EQ(unit_from_name("p_est_kgmps"), "kg*m/s");
  EXPECT_EQ(unit_from_name("load_mass_kg"), "kg");
  EXPECT_EQ(unit_from_name("sample_time_ns"), "ns");
  EXPECT_EQ(unit_from_name("Q_est_C"), "C");
  EXPECT_EQ(unit_from_name("flags"), "");
  EXPECT_EQ(unit_from_name("seq"), "");
}

TEST(RigTopics, EveryTopicListedInOrderWithBookkeepingFirst) {
  const auto& schemas = rig_topic_schemas();
  ASSERT_EQ(schemas.size(), std::size(hasel::dds::kAllTopics));
  for (size_t i = 0; i < schemas.size(); ++i) {
    const auto& s = schemas[i];
    EXPECT_EQ(s.topic, hasel::dds::kAllTopics[i].name);
    ASSERT_GE(s.fields.size(), 3u) << s.topic;
    EXPECT_EQ(s.fields[0].name, "seq");
    EXPECT_EQ(s.fields[1].name, "sample_time_ns");
    EXPECT_EQ(s.fields[2].name, "source_time_ns");
    if (s.per_actuator) {  // keyed by actuator_id (CycleDone has it as a second key)
      ASSERT_GE(s.field_index("actuator_id"), 0) << s.topic;
      EXPECT_TRUE(s.fields[s.field_index("actuator_id")].key) << s.topic;
    }
    EXPECT_EQ(rig_topic_index(s.topic), i);
    // Distinct table names.
    for (size_t j = 0; j < i; ++j) EXPECT_NE(s.table, schemas[j].table);
  }
}

TEST(RigTopics, EncodeMeasurementAndStrings) {
  auto m = test::measurement(3, 42, 1'000'000'000, 0.005);
  m.flags = 5;
  const size_t mi = *rig_topic_index("hasel/eng/measurement");
  const Row r = encode_rig_sample(mi, &m);
  const auto& s = rig_topic_schemas()[mi];
  EXPECT_EQ(std::get<int64_t>(r[s.field_index("seq")]), 42);
  EXPECT_EQ(std::get<int64_t>(r[s.field_index("actuator_id")]), 3);
  EXPECT_DOUBLE_EQ(std::get<double>(r[s.field_index("q_m")]), 0.005);
  EXPECT_EQ(std::get<int64_t>(r[s.field_index("flags")]), 5);
  EXPECT_EQ(rig_instance_key(mi, &m), "actuator_id=3");
  EXPECT_EQ(rig_seq(&m), 42u);

  auto hb = test::zeroed<msg::Heartbeat>();
  std::strcpy(hb.service, "controller-1");
  hb.state = hasel_SERVICE_RUNNING;
  hb.pid = 1234;
  const size_t hi = *rig_topic_index("hasel/sys/heartbeat");
  const Row h = encode_rig_sample(hi, &hb);
  const auto& hs = rig_topic_schemas()[hi];
  EXPECT_EQ(std::get<std::string>(h[hs.field_index("service")]), "controller-1");
  EXPECT_EQ(std::get<int64_t>(h[hs.field_index("state")]), 1);
  EXPECT_EQ(std::get<int64_t>(h[hs.field_index("pid")]), 1234);
  EXPECT_EQ(hs.fields[hs.field_index("state")].enum_labels.at(1), "SERVICE_RUNNING");
  EXPECT_EQ(rig_instance_key(hi, &hb), "service=controller-1");
}

TEST(Writer, RoundTripWithoutDds) {
  const auto db = (temp_dir() / "rt.db").string();
  {
    RecordingWriter w(db, {small_schema()});
    w.set_meta("description", "round trip");
    for (int i = 0; i < 250; ++i) {
      w.append(0,
               Row{int64_t{i}, int64_t{1000 * i}, int64_t{i % 2}, 0.001 * i, int64_t{i % 2},
                   std::string("n") + std::to_string(i)},
               77, 5);
      if (i % 100 == 99) {
        EXPECT_EQ(w.flush(), 100u);
      }
    }
    w.add_run_config({"file:x.json", "run-1", "sim", 0, 0, 0, R"({"load_mass_kg": 0.2})"});
    LossCounter lc;
    lc.observe("test/stream", 77, "actuator_id=0", 0);
    lc.observe("test/stream", 77, "actuator_id=0", 4);
    lc.observe("test/stream", 77, "actuator_id=0", 2);  // late
    w.set_losses(lc.streams());
    w.close();
    EXPECT_EQ(w.rows_written(), 250u);
    EXPECT_EQ(w.batches_written(), 3u);
  }
  RecordingReader r(db);
  const auto meta = r.meta();
  EXPECT_EQ(meta.at("format"), kFormatName);
  EXPECT_EQ(meta.at("format_version"), "1");
  EXPECT_EQ(meta.at("clean_shutdown"), "1");
  EXPECT_EQ(meta.at("description"), "round trip");
  ASSERT_EQ(r.topics().size(), 1u);
  const TopicSchema& t = r.topics()[0];
  EXPECT_EQ(t.table, "test_stream");
  ASSERT_EQ(t.fields.size(), 6u);
  EXPECT_EQ(t.fields[3].unit, "m");
  EXPECT_TRUE(t.fields[2].key);
  EXPECT_EQ(t.fields[4].enum_labels, (std::vector<std::string>{"OFF", "ON"}));
  EXPECT_EQ(r.count("test/stream"), 250);
  EXPECT_EQ(r.count("test/stream", 1), 125);
  EXPECT_EQ(r.actuators("test/stream"), (std::vector<uint32_t>{0, 1}));
  const auto c = r.columns("test/stream", {"sample_time_ns", "q_m"}, 1);
  ASSERT_EQ(c[0].size(), 125u);
  EXPECT_DOUBLE_EQ(c[0][1], 3000);
  EXPECT_DOUBLE_EQ(c[1][1], 0.003);
  EXPECT_THROW(r.columns("test/stream", {"nope"}), RecordingError);
  const auto cfgs = r.run_configs();
  ASSERT_EQ(cfgs.size(), 1u);
  EXPECT_EQ(cfgs[0].run_id, "run-1");
  const auto l = r.losses();
  ASSERT_EQ(l.size(), 1u);
  EXPECT_EQ(l[0].lost, 2u);
  EXPECT_EQ(l[0].late, 1u);
  EXPECT_EQ(l[0].writer, 77);
  // Plain SQL works too (what `sqlite3 rt.db` shows).
  EXPECT_EQ(sql_count(db, "SELECT COUNT(*) FROM test_stream WHERE note = 'n7'"), 1);
  EXPECT_EQ(sql_count(db, "SELECT samples FROM topics WHERE topic = 'test/stream'"), 250);
  EXPECT_EQ(sql_count(db, "SELECT COUNT(*) FROM fields"), 6);
}

TEST(Writer, ClosedRecordingHasIndexVersionFilesAndNoWal) {
  namespace fs = std::filesystem;
  const auto dir = temp_dir();
  const auto db = (dir / "idx.db").string();
  write_file(dir / "scenario.json", R"({"schema": "hasel-scenario/1", "name": "s"})");
  {
    RecordingWriter w(db, {small_schema()});
    w.add_file(read_attachment((dir / "scenario.json").string()));
    for (int i = 0; i < 10; ++i)
      w.append(0,
               Row{int64_t{i}, int64_t{1000 * i}, int64_t{i % 2}, 0.001 * i, int64_t{0},
                   std::string("x")},
               1, 0);
    w.flush();
    EXPECT_TRUE(fs::exists(db + "-wal")) << "WAL mode while recording";
    w.close();
  }
  EXPECT_FALSE(fs::exists(db + "-wal"));
  EXPECT_FALSE(fs::exists(db + "-shm"));
  {
    RecordingReader r(db);
    EXPECT_EQ(r.count("test/stream"), 10);
    EXPECT_FALSE(r.meta().at("hasel_version").empty());
    EXPECT_NE(r.meta().at("hasel_version"), "unknown") << "built from a git checkout";
    const auto files = r.files();
    ASSERT_EQ(files.size(), 1u);
    EXPECT_EQ(files[0].role, "scenario");
    EXPECT_EQ(files[0].path, (dir / "scenario.json").string());
    EXPECT_EQ(files[0].content, R"({"schema": "hasel-scenario/1", "name": "s"})");
  }
  EXPECT_FALSE(fs::exists(db + "-wal")) << "a reader leaves nothing either";
  EXPECT_FALSE(fs::exists(db + "-shm"));
  EXPECT_EQ(sql_count(db,
                      "SELECT COUNT(*) FROM sqlite_master WHERE type='index' AND "
                      "name='test_stream_by_time' AND sql LIKE '%(actuator_id, sample_time_ns)%'"),
            1);
}

TEST(Writer, RefusesExistingFileAndNamesIt) {
  const auto db = (temp_dir() / "exists.db").string();
  { RecordingWriter w(db, {small_schema()}); }
  try {
    RecordingWriter w(db, {small_schema()});
    FAIL() << "no error";
  } catch (const RecordingError& e) {
    EXPECT_NE(std::string(e.what()).find(db), std::string::npos) << e.what();
  }
  WriterOptions o;
  o.overwrite = true;
  EXPECT_NO_THROW(RecordingWriter(db, {small_schema()}, o));
}

TEST(Reader, ErrorsNameTheFile) {
  const auto dir = temp_dir();
  const auto missing = (dir / "missing.db").string();
  try {
    RecordingReader r(missing);
    FAIL();
  } catch (const RecordingError& e) {
    EXPECT_NE(std::string(e.what()).find(missing), std::string::npos);
  }
  const auto text = (dir / "text.db").string();
  std::FILE* f = std::fopen(text.c_str(), "w");
  std::fputs("not sqlite at all, just text to be rejected\n", f);
  std::fclose(f);
  try {
    RecordingReader r(text);
    FAIL();
  } catch (const RecordingError& e) {
    EXPECT_NE(std::string(e.what()).find(text), std::string::npos) << e.what();
  }
}

TEST(Writer, FlushDueByRowsAndPeriod) {
  const auto db = (temp_dir() / "due.db").string();
  WriterOptions o;
  o.batch_rows = 3;
  o.batch_period = std::chrono::milliseconds(50);
  RecordingWriter w(db, {small_schema()}, o);
  const auto t0 = std::chrono::steady_clock::now();
  EXPECT_FALSE(w.flush_due(t0));
  w.append(0, Row{int64_t{0}, int64_t{0}, int64_t{0}, 0.0, int64_t{0}, std::string()}, 1, 0);
  EXPECT_FALSE(w.flush_due(std::chrono::steady_clock::now()));
  EXPECT_TRUE(w.flush_due(std::chrono::steady_clock::now() + std::chrono::milliseconds(60)));
  w.append(0, Row{int64_t{1}, int64_t{0}, int64_t{0}, 0.0, int64_t{0}, std::string()}, 1, 0);
  w.append(0, Row{int64_t{2}, int64_t{0}, int64_t{0}, 0.0, int64_t{0}, std::string()}, 1, 0);
  EXPECT_TRUE(w.flush_due(std::chrono::steady_clock::now()));
  EXPECT_THROW(w.append(0, Row{int64_t{1}}, 1, 0), RecordingError);  // wrong width
}

// Out of order: Cyclone can deliver a reliable writer's samples out of order while a newly
// matched reader catches up. A late seq fills its gap (not lost, not a duplicate).
TEST(Loss, LateSamplesFillTheirGap) {
  LossCounter lc;
  for (uint64_t s : {0, 2, 3, 1, 4, 9, 7, 7, 10}) lc.observe("t", 1, "a", s);
  auto st = lc.streams();
  ASSERT_EQ(st.size(), 1u);
  EXPECT_EQ(st[0].received, 9u);
  EXPECT_EQ(st[0].late, 2u);        // 1 and the first 7
  EXPECT_EQ(st[0].duplicates, 1u);  // the second 7
  EXPECT_EQ(st[0].lost, 3u);        // 5, 6, 8
  EXPECT_EQ(st[0].gaps, 2u);
  EXPECT_EQ(lc.total_lost(), 3u);
  // The start of a stream arriving late: 3 then 1 then 0 (2 still missing), then 2.
  for (uint64_t s : {3, 4, 1, 0}) lc.observe("t", 2, "a", s);
  EXPECT_EQ(lc.streams()[1].lost, 1u);
  EXPECT_EQ(lc.streams()[1].first_seq, 0u);
  lc.observe("t", 2, "a", 2);
  st = lc.streams();
  EXPECT_EQ(st[1].lost, 0u);
  EXPECT_EQ(st[1].late, 3u);
  EXPECT_EQ(st[1].restarts, 0u);
  // Later on a seq 0 is a restart again, not a late start.
  for (uint64_t s = 5; s < 100; ++s) lc.observe("t", 2, "a", s);
  lc.observe("t", 2, "a", 0);
  EXPECT_EQ(lc.streams()[1].restarts, 1u);
  EXPECT_EQ(lc.total_lost(), 3u);
}

TEST(Loss, SequenceGapsPerStream) {
  LossCounter lc;
  // Late join: the first seq (5) is a baseline, not 5 lost samples.
  for (uint64_t s : {5, 6, 7, 10, 11, 15}) lc.observe("t", 1, "actuator_id=0", s);
  // Another actuator on the same writer: its own sequence.
  for (uint64_t s : {0, 1, 2, 3}) lc.observe("t", 1, "actuator_id=1", s);
  // Another writer of the same instance: its own sequence too.
  for (uint64_t s : {0, 2}) lc.observe("t", 2, "actuator_id=0", s);
  // Duplicate and restart.
  lc.observe("t", 1, "actuator_id=1", 2);
  lc.observe("t", 1, "actuator_id=1", 0);
  lc.observe("t", 1, "actuator_id=1", 1);
  EXPECT_EQ(lc.total_lost(), 2u + 3u + 1u);
  EXPECT_EQ(lc.total_received(), 6u + 4u + 2u + 3u);
  const auto st = lc.streams();
  ASSERT_EQ(st.size(), 3u);
  EXPECT_EQ(st[0].key, "actuator_id=0");
  EXPECT_EQ(st[0].writer, 1);
  EXPECT_EQ(st[0].lost, 5u);
  EXPECT_EQ(st[0].gaps, 2u);
  EXPECT_EQ(st[0].first_seq, 5u);
  EXPECT_EQ(st[0].last_seq, 15u);
  EXPECT_EQ(st[1].writer, 2);
  EXPECT_EQ(st[1].lost, 1u);
  EXPECT_EQ(st[2].key, "actuator_id=1");
  EXPECT_EQ(st[2].lost, 0u);
  EXPECT_EQ(st[2].duplicates, 1u);
  EXPECT_EQ(st[2].restarts, 1u);
  EXPECT_NE(lc.report().find("6 lost"), std::string::npos) << lc.report();
  // Heads: 5 samples before the first recorded one of (1, actuator_id=0), none elsewhere.
  EXPECT_EQ(st[0].head(), 5u);
  EXPECT_EQ(st[1].head(), 0u);
  EXPECT_EQ(lc.total_head(), 5u);
  EXPECT_NE(lc.report().find("5 before the first sample of a stream (head)"), std::string::npos)
      << lc.report();
}

// A child process writes batches of kBatch rows, reporting each commit through a pipe, and
// is SIGKILLed while it keeps writing. Every reported batch must be readable; no partial one.
TEST(Writer, SurvivesKill9OfTheWriter) {
  constexpr int kBatch = 100, kReported = 20;
  const auto db = (temp_dir() / "killed.db").string();
  int fds[2];
  ASSERT_EQ(pipe(fds), 0);
  const pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    close(fds[0]);
    try {
      RecordingWriter w(db, {small_schema()});
      for (int64_t b = 0;; ++b) {
        for (int64_t i = 0; i < kBatch; ++i) {
          w.append(
              0, Row{b * kBatch + i, int64_t{0}, int64_t{0}, 1.0, int64_t{0}, std::string(40, 'x')},
              1, 0);
        }
        w.flush();
        const char c = 'b';
        if (write(fds[1], &c, 1) != 1) _exit(3);
      }
    } catch (...) {
      _exit(2);
    }
  }
  close(fds[1]);
  int got = 0;
  char c;
  while (got < kReported && read(fds[0], &c, 1) == 1) ++got;
  ASSERT_EQ(got, kReported);
  ASSERT_EQ(kill(pid, SIGKILL), 0);
  int status = 0;
  ASSERT_EQ(waitpid(pid, &status, 0), pid);
  EXPECT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL);
  while (read(fds[0], &c, 1) == 1) ++got;  // batches committed after the 20th
  close(fds[0]);

  RecordingReader r(db);
  EXPECT_EQ(r.meta().count("clean_shutdown"), 0u);
  const int64_t rows = r.count("test/stream");
  EXPECT_GE(rows, int64_t{got} * kBatch);      // every reported commit is there
  EXPECT_LE(rows, int64_t{got + 1} * kBatch);  // at most the one being reported
  EXPECT_EQ(rows % kBatch, 0) << "partial batch visible";
  EXPECT_EQ(sql_count(db, "SELECT samples FROM topics"), rows);
  EXPECT_EQ(sql_count(db, "SELECT MAX(seq) + 1 FROM test_stream"), rows);
  std::printf("kill -9: %d batches reported, %lld rows readable\n", got,
              static_cast<long long>(rows));
}

TEST(Writer, Throughput) {
  const auto db = (temp_dir() / "speed.db").string();
  const auto& schemas = rig_topic_schemas();
  const size_t mi = *rig_topic_index("hasel/eng/measurement");
  RecordingWriter w(db, schemas);
  constexpr int kRows = 100000;
  const auto t0 = std::chrono::steady_clock::now();
  for (int i = 0; i < kRows; ++i) {
    const auto m = test::measurement(i % 4, i / 4, int64_t{i} * 250000, 1e-3);
    w.append(mi, encode_rig_sample(mi, &m), 1, 0);
    if (w.pending() >= 2000) w.flush();
  }
  w.close();
  const double dt = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  std::printf("writer: %d Measurement rows in %.3f s = %.0f rows/s (batches of 2000)\n", kRows, dt,
              kRows / dt);
  RecordingReader r(db);
  EXPECT_EQ(r.count("hasel/eng/measurement"), kRows);
  EXPECT_GT(kRows / dt, 20000.0);
}

}  // namespace
}  // namespace hasel::recording
