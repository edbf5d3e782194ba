// Recording -> experiment CSV, read back with hasel::io::read_experiment.
#include <cmath>
#include <fstream>

#include "hasel/io/experiment_csv.hpp"
#include "hasel/recording/export.hpp"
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
  rc.config_json = R"({"plant": {"load_mass_kg": 0.2}, "model_file": "deploy/models/default_rig.json"})";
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
  EXPECT_DOUBLE_EQ(e.column("v_V")[0], 20.0);   // truth at k = 2
  EXPECT_DOUBLE_EQ(e.column("v_V")[10], 120.0);
  EXPECT_NEAR(e.column("q_m")[0], 1e-4 * 2 + 1, 1e-12);
  EXPECT_NEAR(e.column("i_A")[0], (1e-4 * 2 + 1) * 1e-3, 1e-12);
  ASSERT_TRUE(e.has("q_ref_m"));
  EXPECT_NEAR(e.column("q_ref_m")[0], 0.0, 1e-12);   // Reference at k = 0 (nearest previous)
  EXPECT_NEAR(e.column("q_ref_m")[4], 0.005, 1e-12); // k = 6 -> Reference at k = 5
  ASSERT_TRUE(e.has("q_true_m"));
  EXPECT_FALSE(e.has("v_cmd_V"));  // no VoltageCommand recorded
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
  EXPECT_EQ(r.v_source, "AmplifierStatus.output_V");
  const auto csv = (dir / "out.csv").string();
  io::write_experiment(r.experiment, csv);
  const io::Experiment e = io::read_experiment(csv);
  ASSERT_EQ(e.rows(), 99u);
  EXPECT_DOUBLE_EQ(e.column("v_V")[0], 20.0);
  EXPECT_DOUBLE_EQ(e.meta.at("load_mass_kg").get<double>(), 0.2);  // from the run config
  EXPECT_FALSE(e.has("q_true_m"));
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

}  // namespace
}  // namespace hasel::recording
