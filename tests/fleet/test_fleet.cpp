// Many actuators (issue 5 section 5): one process per service serving 4 actuators as keyed
// instances, the recorder recording them; loopback, one domain id and tag per run:
//   230 single-actuator lockstep baseline   231 4-actuator lockstep
//   232 4-actuator real time at 250 Hz      (config errors spawn no DDS)
//
// Lockstep: the plant gives actuator i the noise seed `seed + i`, so actuator 0 of the
// 4-actuator run IS the single-actuator run (bit-identical truth and commands: the nodes are
// independent and the lockstep is deterministic) and actuators 1-3 are the same run with other
// noise: their metrics match the baseline's within the noise (the tracking error is a lag of
// ~30 um, the laser noise 1 um).
#include <gtest/gtest.h>

#include <iostream>

#include "fleet_run.hpp"
#include "hasel/control/metrics.hpp"

using namespace hasel;
using fleet::FleetRun;
using nlohmann::json;
namespace fs = std::filesystem;

namespace {

const fleet::Executables kExe = fleet::built_executables();

json config(const std::string& file, double duration_s, int actuators) {
  json j = fleet::rig_config(HASEL_SOURCE_DIR, file);
  j["plant_simulator"]["duration_s"] = duration_s;
  if (actuators > 1) {
    j.erase("actuator_id");
    j["actuator_count"] = actuators;
  }
  return j;
}

control::Metrics metrics_of(const fleet::Trace& tr, const json& cfg, double duration_s) {
  auto sf = control::load_scenario_file(cfg["scenario"].get<std::string>());
  auto cf = control::load_controller_file(cfg["controller_file"].get<std::string>());
  auto c = control::with_controller(sf.config, cf);
  c.duration_s = duration_s;
  return control::compute_metrics({tr.t, tr.q, tr.qr, tr.v, tr.v}, c.reference, {}, c.metrics);
}

void print_summaries(const FleetRun& run) {
  for (const char* k :
       {"plant_simulator", "controller", "sensor_acquisition", "amplifier_output"}) {
    std::cout << "  " << k << ": " << run.summary(k).dump() << "\n";
  }
}

// The config error a service exits with (status 2), without DDS.
std::pair<int, std::string> config_error(const std::string& exe, const json& cfg,
                                         const std::string& name) {
  const auto dir =
      fs::temp_directory_path() / ("hasel_fleet_cfg_" + name + "-" + std::to_string(getpid()));
  fs::create_directories(dir);
  const std::string path = (dir / "rig.json").string(), log = (dir / "log").string();
  std::ofstream(path) << cfg.dump(2);
  fleet::Child c(exe, {"--config", path, "--domain", "239", "--tag", name}, log);
  const auto st = c.wait(30);
  const std::string out = fleet::slurp(log);
  fs::remove_all(dir);
  return {st.value_or(-1), out};
}

}  // namespace

TEST(Fleet, LockstepFourActuatorsTrackLikeOne) {
  const double D = 1.0;
  const int64_t ticks = std::llround(D / 1e-3) + 1;
  fleet::Trace base;
  {
    FleetRun run(kExe, "fleet1", 230, config("rig_lockstep.json", D, 1));
    const auto st = run.finish(180);
    ASSERT_TRUE(st && *st == 0) << run.logs();
    recording::RecordingReader r(run.db());
    base = fleet::trace_of(r, 0);
    ASSERT_EQ(static_cast<int64_t>(base.t.size()), ticks) << run.logs();
    EXPECT_EQ(fleet::losses_of(r).total, 0u);
  }
  const json cfg = config("rig_lockstep.json", D, 4);
  FleetRun run(kExe, "fleet4", 231, cfg);
  const auto st = run.finish(300);
  ASSERT_TRUE(st && *st == 0) << run.logs();
  print_summaries(run);
  const json ps = run.summary("plant_simulator");
  EXPECT_EQ(ps["actuators"], 4);
  EXPECT_EQ(ps["ticks"], ticks);
  EXPECT_EQ(run.summary("controller")["steps"], 4 * ticks);
  recording::RecordingReader r(run.db());
  const auto loss = fleet::losses_of(r);
  EXPECT_EQ(loss.total, 0u) << "recorder loss in lockstep (reliable keep-all)";
  EXPECT_EQ(r.actuators("hasel/dev/adc_frame"), (std::vector<uint32_t>{0, 1, 2, 3}));
  const auto mb = metrics_of(base, cfg, D);
  std::cout << "  single actuator: rms " << mb.rms_error_m * 1e6 << " um, max "
            << mb.max_abs_error_m * 1e6 << " um\n";
  for (uint32_t a = 0; a < 4; ++a) {
    const fleet::Trace tr = fleet::trace_of(r, a);
    ASSERT_EQ(static_cast<int64_t>(tr.t.size()), ticks) << "actuator " << a;
    const auto m = metrics_of(tr, cfg, D);
    double max_dq = 0;
    for (size_t i = 0; i < tr.q.size(); ++i)
      max_dq = std::max(max_dq, std::fabs(tr.q[i] - base.q[i]));
    std::cout << "  actuator " << a << ": rms " << m.rms_error_m * 1e6 << " um, max "
              << m.max_abs_error_m * 1e6 << " um, max |q - q_single| " << max_dq * 1e6 << " um\n";
    if (a == 0) {
      for (size_t i = 0; i < tr.q.size(); ++i) {
        ASSERT_EQ(tr.q[i], base.q[i]) << "actuator 0, tick " << i;
        ASSERT_EQ(tr.v[i], base.v[i]) << "actuator 0, tick " << i;
      }
    } else {
      EXPECT_GT(max_dq, 0.0) << "actuator " << a << " has its own noise seed";
      EXPECT_LT(max_dq, 10e-6);
      EXPECT_NEAR(m.rms_error_m, mb.rms_error_m, 0.05 * mb.rms_error_m + 0.5e-6);
      EXPECT_NEAR(m.max_abs_error_m, mb.max_abs_error_m, 0.1 * mb.max_abs_error_m + 1e-6);
    }
  }
}

// Real time at 250 Hz: at 1 kHz four actuators need about 1.5 of this machine's 2 cores (the
// six processes, measured with ps while bench_fleet ran), which a machine shared with builds
// does not have (97 % loop deadline misses at 1 kHz, 12-30 % at 500 Hz, where a stall of tens of
// ms sometimes throws the loop to full stroke); bench_fleet measures 1 kHz and reports it. The
// plateau criterion is the median e_r (< 10 %), robust to a short burst of late ticks.
TEST(Fleet, RealtimeFourActuatorsTrackAndReportDeadlines) {
  json cfg = config("rig_realtime.json", 2.5, 4);
  cfg["period_s"] = 0.004;
  cfg["reference_generator"]["rate_Hz"] = 250;
  FleetRun run(kExe, "fleetrt", 232, cfg);
  const auto st = run.finish(120);
  ASSERT_TRUE(st && *st == 0) << run.logs();
  print_summaries(run);
  const json ps = run.summary("plant_simulator"), cs = run.summary("controller");
  ASSERT_TRUE(ps.is_object() && cs.is_object()) << run.logs();
  EXPECT_EQ(ps["actuators"], 4);
  ASSERT_TRUE(ps.contains("deadline_misses"));
  ASSERT_TRUE(cs["adc_to_command"].contains("deadline_misses"));
  const uint64_t ticks = ps["ticks"];
  std::cout << "  plant: " << ticks << " ticks, deadline misses " << ps["deadline_misses"]
            << " (schedule " << ps["schedule_lateness"]["deadline_misses"] << ", ADC->DAC "
            << ps["adc_to_dac"]["deadline_misses"] << " of " << ps["adc_to_dac"]["count"]
            << "), ADC->DAC p99 " << ps["adc_to_dac"]["p99_us"]
            << " us; controller ADC->command p99 " << cs["adc_to_command"]["p99_us"]
            << " us, misses " << cs["adc_to_command"]["deadline_misses"] << " of "
            << cs["adc_to_command"]["count"] << "\n";
  recording::RecordingReader r(run.db());
  auto loss = fleet::losses_of(r);
  std::cout << "  recorder: " << loss.received << " samples, " << loss.total
            << " lost by sequence gaps\n";
  for (uint32_t a = 0; a < 4; ++a) {
    EXPECT_GT(r.count("hasel/sim/truth", a), 500) << "actuator " << a;
    // Loss accounting is per instance: each actuator's stream is counted on its own.
    EXPECT_TRUE(loss.by_key.count("actuator_id=" + std::to_string(a))) << "actuator " << a;
    const auto e = fleet::realtime_plateau_er(r, a);
    std::cout << "  actuator " << a << ": e_r on the 0.5 mm plateau mean " << e.mean << ", median "
              << e.median << " (" << e.n << " samples), lost "
              << loss.by_key["actuator_id=" + std::to_string(a)] << "\n";
    EXPECT_GT(e.n, 100) << "actuator " << a;
    EXPECT_LT(e.median, 0.1) << "actuator " << a;
  }
  run.keep = ::testing::Test::HasFailure();
  if (run.keep) std::cout << "  run folder kept: " << run.dir() << "\n";
}

TEST(Fleet, ConfigErrorsNameTheKey) {
  // Lockstep: every peer process must serve the plant's actuators.
  json cfg = config("rig_lockstep.json", 0.1, 4);
  cfg["controller"]["actuators"] = json::array({0, 1});
  auto [st, out] = config_error(HASEL_PLANT_SIMULATOR_EXE, cfg, "peers");
  EXPECT_EQ(st, 2) << out;
  EXPECT_NE(out.find("plant_simulator.peers: controller serves actuators-0..1 but the plant serves "
                     "actuators-0..3"),
            std::string::npos)
      << out;
  // The IIO backend drives one actuator.
  json iio = config("rig_lockstep.json", 0.1, 2);
  iio["sensor_acquisition"]["device"] = "iio";
  std::tie(st, out) = config_error(HASEL_SENSOR_ACQUISITION_EXE, iio, "iio");
  EXPECT_EQ(st, 2) << out;
  EXPECT_NE(out.find("sensor_acquisition.device: iio serves one actuator"), std::string::npos)
      << out;
  json bad = config("rig_lockstep.json", 0.1, 1);
  bad["actuators"] = json::array({0, 0});
  std::tie(st, out) = config_error(HASEL_CONTROLLER_EXE, bad, "dup");
  EXPECT_EQ(st, 2) << out;
  EXPECT_NE(out.find("actuators: duplicate actuator id"), std::string::npos) << out;
}
