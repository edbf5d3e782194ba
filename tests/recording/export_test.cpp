// Recording -> experiment CSV, read back with hasel::io::read_experiment.
#include "hasel/recording/export.hpp"

#include <sqlite3.h>

#include <algorithm>
#include <cmath>
#include <fstream>
#include <tuple>

#include "hasel/io/experiment_csv.hpp"
#include "hasel/recording/reader.hpp"
#include "hasel/recording/rig_topics.hpp"
#include "hasel/recording/writer.hpp"
#include "test_support.hpp"

namespace hasel::recording {
namespace {

using test::temp_dir;

size_t idx(std::string_view topic) { return *rig_topic_index(topic); }

template <typename T>
void put(RecordingWriter& w, const T& s) {
  const size_t i = idx(hasel::dds::TopicTraits<T>::name);
  w.append(i, encode_rig_sample(i, &s), 1, 0);
}

// Measurement every 1 ms (actuators 1 and 2), SimTruth every 1 ms starting 2 ms late, a
// Reference every 5 ms, one RunConfig.
std::string make_recording(const std::filesystem::path& dir, bool with_truth) {
  const auto db = (dir / "run.db").string();
  RecordingWriter w(db, rig_topic_schemas());
  const int64_t t0 = 5'000'000'000;
  for (int k = 0; k < 100; ++k) {
    const int64_t t = t0 + k * 1'000'000;
    for (uint32_t a : {1u, 2u}) put(w, test::measurement(a, k, t, 1e-4 * k + a));
    if (with_truth && k >= 2) put(w, test::truth(1, k - 2, t, 10.0 * k));
    if (!with_truth) {
      auto amp = test::zeroed<msg::AmplifierStatus>();
      amp.actuator_id = 1;
      amp.seq = k;
      amp.sample_time_ns = t;
      amp.output_V = 20.0 * k;
      if (k >= 1) put(w, amp);
    }
    if (k % 5 == 0) {
      auto ref = test::zeroed<msg::Reference>();
      ref.actuator_id = 1;
      ref.seq = k / 5;
      ref.sample_time_ns = t;
      ref.q_ref_m = 0.001 * k;
      put(w, ref);
    }
  }
  RunConfigRow rc;
  rc.origin = "dds";
  rc.run_id = "run-7";
  rc.service = "plant_simulator";
  rc.config_json =
      R"({"plant": {"load_mass_kg": 0.2}, "model_file": "deploy/models/default_rig.json"})";
  w.add_run_config(rc);
  w.close();
  return db;
}

TEST(Export, SimTruthVoltageAlignedOnMeasurement) {
  const auto dir = temp_dir();
  const auto db = make_recording(dir, true);
  ExportOptions o;
  o.actuator = 1;
  const ExportResult r = export_experiment(db, o);
  EXPECT_EQ(r.v_source, "SimTruth.v_applied_V");
  EXPECT_EQ(r.dropped_leading, 2u);  // measurements before the first truth sample
  const auto csv = (dir / "out.csv").string();
  io::write_experiment(r.experiment, csv);

  const io::Experiment e = io::read_experiment(csv);
  ASSERT_EQ(e.rows(), 98u);
  const std::vector<std::string> first4(e.columns.begin(), e.columns.begin() + 4);
  EXPECT_EQ(first4, io::required_columns());
  EXPECT_DOUBLE_EQ(e.column("t_s")[0], 0.0);
  EXPECT_NEAR(e.column("t_s")[1], 1e-3, 1e-12);
  EXPECT_DOUBLE_EQ(e.column("v_V")[0], 20.0);  // truth at k = 2
  EXPECT_DOUBLE_EQ(e.column("v_V")[10], 120.0);
  EXPECT_NEAR(e.column("q_m")[0], 1e-4 * 2 + 1, 1e-12);
  EXPECT_NEAR(e.column("i_A")[0], (1e-4 * 2 + 1) * 1e-3, 1e-12);
  ASSERT_TRUE(e.has("q_ref_m"));
  EXPECT_NEAR(e.column("q_ref_m")[0], 0.0, 1e-12);    // Reference at k = 0 (nearest previous)
  EXPECT_NEAR(e.column("q_ref_m")[4], 0.005, 1e-12);  // k = 6 -> Reference at k = 5
  ASSERT_TRUE(e.has("q_true_m"));
  EXPECT_FALSE(e.has("v_cmd_V"));                                   // no VoltageCommand recorded
  EXPECT_DOUBLE_EQ(e.meta.at("load_mass_kg").get<double>(), 0.06);  // from SimTruth
  EXPECT_EQ(e.meta.at("model_file"), "deploy/models/default_rig.json");
  EXPECT_EQ(e.meta.at("actuator_id"), 1);
}

TEST(Export, AmplifierOutputAndConfigMassWithoutTruth) {
  const auto dir = temp_dir();
  const auto db = make_recording(dir, false);
  ExportOptions o;
  o.actuator = 1;
  const ExportResult r = export_experiment(db, o);
  // No SimTruth: hardware. v_V is the amplifier's measured output (the monitor), which
  // Measurement carries from the first sample on.
  EXPECT_EQ(r.v_source, "Measurement.v_monitor_V");
  const auto csv = (dir / "out.csv").string();
  io::write_experiment(r.experiment, csv);
  const io::Experiment e = io::read_experiment(csv);
  ASSERT_EQ(e.rows(), 100u);
  EXPECT_DOUBLE_EQ(e.column("v_V")[0], 100 + 1);
  ASSERT_TRUE(e.has("v_monitor_V"));
  EXPECT_DOUBLE_EQ(e.column("v_monitor_V")[10], e.column("v_V")[10]);
  EXPECT_DOUBLE_EQ(e.meta.at("load_mass_kg").get<double>(), 0.2);  // from the run config
  EXPECT_FALSE(e.has("q_true_m"));
}

TEST(Export, HardwareVoltageIsTheMonitorAndTheDacCommandIsKept) {
  const auto dir = temp_dir();
  const auto db = (dir / "hw.db").string();
  {
    RecordingWriter w(db, rig_topic_schemas());
    for (int k = 0; k < 50; ++k) {
      const int64_t t = 1'000'000'000 + k * 1'000'000;
      auto m = test::measurement(3, k, t, 1e-4 * k);
      m.v_monitor_V = 900.0 + k;  // the amplifier lags the command: 1000 + 10 k
      put(w, m);
      auto d = test::zeroed<msg::DacCommand>();
      d.actuator_id = 3;
      d.seq = k;
      d.sample_time_ns = t;
      d.dac_V = 1.0 + 0.01 * k;
      const size_t i = idx(hasel::dds::TopicTraits<msg::DacCommand>::name);
      w.append(i, encode_rig_sample(i, &d), 1, 0, "rig");
    }
    RunConfigRow rc;
    rc.origin = "file:rig_iio.json";
    rc.config_json = R"({"amplifier_output": {"gain_V_per_V": 1000}})";
    w.add_run_config(rc);
    w.close();
  }
  const ExportResult r = export_experiment(db);
  EXPECT_EQ(r.v_source, "Measurement.v_monitor_V");
  EXPECT_EQ(r.partition, "rig");
  const io::Experiment& e = r.experiment;
  ASSERT_EQ(e.rows(), 50u);
  EXPECT_DOUBLE_EQ(e.column("v_V")[20], 920.0);
  EXPECT_DOUBLE_EQ(e.column("v_monitor_V")[20], 920.0);
  ASSERT_TRUE(e.has("v_dac_V"));
  EXPECT_NEAR(e.column("v_dac_V")[20], 1200.0, 1e-9);
}

TEST(Export, ErrorsNameTheFile) {
  const auto dir = temp_dir();
  const auto db = make_recording(dir, true);
  try {
    export_experiment(db);  // two actuators, none chosen
    FAIL();
  } catch (const RecordingError& e) {
    EXPECT_NE(std::string(e.what()).find(db), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("--actuator"), std::string::npos) << e.what();
  }
  ExportOptions o;
  o.actuator = 9;
  EXPECT_THROW(export_experiment(db, o), RecordingError);
  const auto empty = (dir / "empty.db").string();
  { RecordingWriter w(empty, rig_topic_schemas()); }
  try {
    export_experiment(empty);
    FAIL();
  } catch (const RecordingError& e) {
    EXPECT_NE(std::string(e.what()).find(empty), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("Measurement"), std::string::npos) << e.what();
  }
}

// Cells SQLite would read as 0 (NULL, text), an unknown format_version and a --partition that
// matches nothing are errors that name what is wrong, not silently different exports.
void exec_sql(const std::string& db, const std::string& sql) {
  sqlite3* h = nullptr;
  ASSERT_EQ(sqlite3_open(db.c_str(), &h), SQLITE_OK);
  char* err = nullptr;
  EXPECT_EQ(sqlite3_exec(h, sql.c_str(), nullptr, nullptr, &err), SQLITE_OK) << (err ? err : "");
  sqlite3_free(err);
  sqlite3_close(h);
}

std::string export_error(const std::string& db, const ExportOptions& o = {}) {
  try {
    export_experiment(db, o);
  } catch (const RecordingError& e) {
    return e.what();
  }
  return "(no error)";
}

TEST(Export, BadCellsVersionAndPartitionAreErrors) {
  const auto dir = temp_dir();
  ExportOptions one;
  one.actuator = 1;
  const std::string table = table_name_for(hasel::dds::topic_names::kMeasurement);
  // A text cell in a real column, a NULL in an integer one (a NULL real is a recorded NaN).
  for (const auto& [column, cell, what] : {std::tuple{"q_m", "'abc'", "text cell"},
                                           std::tuple{"sample_time_ns", "NULL", "NULL cell"}}) {
    SCOPED_TRACE(column);
    const auto db = make_recording(dir, true);
    ASSERT_NO_THROW(export_experiment(db, one));
    exec_sql(db,
             "UPDATE " + table + " SET " + column + "=" + cell + " WHERE seq=3 AND actuator_id=1");
    const std::string e = export_error(db, one);
    EXPECT_NE(e.find(db), std::string::npos) << e;
    EXPECT_NE(e.find(std::string("column ") + column), std::string::npos) << e;
    EXPECT_NE(e.find(what), std::string::npos) << e;
    std::filesystem::remove(db);
  }
  {
    const auto db = make_recording(dir, true);
    exec_sql(db, "UPDATE " + table + " SET q_m=NULL WHERE seq=3 AND actuator_id=1");
    const auto e = export_experiment(db, one).experiment;
    const auto& q = e.column("q_m");
    EXPECT_EQ(std::count_if(q.begin(), q.end(), [](double x) { return std::isnan(x); }), 1);
    std::filesystem::remove(db);
  }
  {
    // A recorder killed before its close: the export warns and names the recovered range.
    const auto db = make_recording(dir, true);
    EXPECT_TRUE(export_experiment(db, one).warnings.empty());
    exec_sql(db, "DELETE FROM meta WHERE key='clean_shutdown'");
    const auto res = export_experiment(db, one);
    ASSERT_EQ(res.warnings.size(), 1u);
    EXPECT_NE(res.warnings[0].find("not closed cleanly"), std::string::npos) << res.warnings[0];
    EXPECT_NE(res.warnings[0].find("5000000000..5099000000 (0.099 s, 100 rows)"), std::string::npos)
        << res.warnings[0];
    std::filesystem::remove(db);
  }
  {
    const auto db = make_recording(dir, true);
    exec_sql(db, "UPDATE meta SET value='99' WHERE key='format_version'");
    const std::string e = export_error(db, one);
    EXPECT_NE(e.find("'format_version': '99'"), std::string::npos) << e;
    std::filesystem::remove(db);
  }
  {
    const auto db = make_recording(dir, true);
    ExportOptions o = one;
    o.partition = "nope";
    const std::string e = export_error(db, o);
    EXPECT_NE(e.find("--partition 'nope' matches no recorded partition"), std::string::npos) << e;
    o.partition = "";  // what make_recording wrote the truth in
    EXPECT_NO_THROW(export_experiment(db, o));
  }
}

// A rig (partition "sim") and its shadow twin (partition "shadow") write the same topics: the
// partition column keeps them apart, and --shadow puts the twin's truth beside the rig's.
TEST(Export, ShadowTwinSideBySide) {
  const auto dir = temp_dir();
  const auto db = (dir / "shadow.db").string();
  {
    RecordingWriter w(db, rig_topic_schemas());
    const size_t ti = idx(hasel::dds::TopicTraits<msg::SimTruth>::name);
    for (int k = 0; k < 50; ++k) {
      const int64_t t = k * 1'000'000;
      put(w, test::measurement(0, k, t, 1e-4 * k));
      auto rig = test::truth(0, k, t, 10.0 * k);
      auto twin = test::truth(0, k, t, 10.0 * k);
      twin.q_m = 2e-6 * k;
      twin.i_A = 3e-6;
      w.append(ti, encode_rig_sample(ti, &rig), 1, 0, "sim");
      w.append(ti, encode_rig_sample(ti, &twin), 2, 0, "shadow");
    }
    w.close();
  }
  RecordingReader r(db);
  const std::string truth(hasel::dds::topic_names::kSimTruth);
  EXPECT_EQ(r.partitions(truth), (std::vector<std::string>{"shadow", "sim"}));
  EXPECT_EQ(r.count(truth), 100);
  EXPECT_EQ(r.count(truth, 0u, std::string("shadow")), 50);
  EXPECT_EQ(r.partitions(std::string(hasel::dds::topic_names::kMeasurement)),
            std::vector<std::string>{""});
  // Ambiguous without naming the twin (or the rig's partition).
  try {
    export_experiment(db);
    FAIL();
  } catch (const RecordingError& e) {
    EXPECT_NE(std::string(e.what()).find("--shadow"), std::string::npos) << e.what();
  }
  ExportOptions rig_only;
  rig_only.partition = "sim";
  const auto rig_cols = export_experiment(db, rig_only).experiment.columns;
  EXPECT_EQ(std::find(rig_cols.begin(), rig_cols.end(), "q_sim_m"), rig_cols.end());
  ExportOptions o;
  o.shadow = "shadow";
  const ExportResult res = export_experiment(db, o);
  EXPECT_EQ(res.partition, "sim");
  const auto csv = (dir / "side.csv").string();
  io::write_experiment(res.experiment, csv);
  const io::Experiment e = io::read_experiment(csv);
  ASSERT_EQ(e.rows(), 50u);
  for (size_t k = 0; k < 50; ++k) {
    EXPECT_NEAR(e.column("q_true_m")[k], 10e-6 * k, 1e-15);  // rig truth
    EXPECT_NEAR(e.column("q_sim_m")[k], 2e-6 * k, 1e-15);    // the twin's
    EXPECT_NEAR(e.column("i_sim_A")[k], 3e-6, 1e-18);
    EXPECT_NEAR(e.column("v_sim_V")[k], 10.0 * k, 1e-12);
  }
  EXPECT_EQ(e.meta.at("shadow_partition"), "shadow");
  o.shadow = "nope";
  o.partition = "sim";
  try {
    export_experiment(db, o);
    FAIL();
  } catch (const RecordingError& e) {
    EXPECT_NE(std::string(e.what()).find("partition 'nope'"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace hasel::recording
