// Device partitions, the IIO backend and the shadow twin, end to end (label integration, run
// serially). The service executables are spawned as child processes; this test process joins
// over loopback DDS as "test_driver". Domain ids 170-179, a discovery tag per test:
//   170 dds vs iio (lockstep, fake sysfs tree)   171 iio in real time at 1 kHz
//   172 two rigs in two partitions, one domain   173 shadow twin + recorder + side-by-side export
//   174 iio start-up errors                       175 shadow twin in real time
//   176-178 stalled recorder vs the lockstep loop (5 s, 8 s, unstalled reference)
#include <gtest/gtest.h>
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <tuple>
#include <vector>

#include "hasel/control/config_files.hpp"
#include "hasel/control/metrics.hpp"
#include "hasel/dds/dds.hpp"
#include "hasel/deploy/process.hpp"
#include "hasel/io/experiment_csv.hpp"
#include "hasel/recording/export.hpp"
#include "hasel/recording/reader.hpp"
#include "hasel/recording/schema.hpp"
#include "hasel/service/runtime.hpp"
#include "lockstep_trace.hpp"
#include "rig_files.hpp"

namespace fs = std::filesystem;
using nlohmann::json;
using namespace hasel;

namespace {

const std::string kSrc = HASEL_SOURCE_DIR;
const std::map<std::string, std::string>& kExe = rig_test::service_executables();
const std::vector<std::string>& kRigServices = rig_test::kLoopServices;

std::string slurp(const std::string& path) { return deploy::read_file(path); }

json summary_of(const std::string& log) { return deploy::summary_in_log(log); }

// The services and the recorder: stdout + stderr into a log; SIGTERM, then SIGKILL after 5 s,
// on destruction.
using Child = deploy::ChildProcess;

json rig_config(const std::string& file) {
  const std::string dir = kSrc + "/deploy/services/";
  json j = json::parse(slurp(dir + file));
  for (const char* k : {"scenario", "controller_file"}) {
    if (j.contains(k))
      j[k] = fs::absolute(dir + j[k].get<std::string>()).lexically_normal().string();
  }
  return j;
}

/// A tmpfs folder when there is one (a rename on ext4 costs ~1 ms, on tmpfs ~60 us).
fs::path scratch_dir(const std::string& name) {
  std::error_code ec;
  const fs::path base =
      fs::is_directory("/dev/shm", ec) ? fs::path("/dev/shm") : fs::temp_directory_path();
  const fs::path d = base / ("hasel_dev_it_" + name + "_" + std::to_string(getpid()));
  fs::remove_all(d, ec);
  fs::create_directories(d);
  return d;
}

// What the test sees on the bus, by partition for the device/simulation topics.
struct Bus {
  std::vector<msg::SimTruth> truth;
  std::vector<msg::AdcFrame> adc;
  std::vector<msg::DacCommand> dac;
};

/// The test's own participant: heartbeat "test_driver", engineering readers, and device /
/// simulation readers in any number of partitions.
class Driver {
 public:
  Driver(int domain, const std::string& tag, service::Mode mode,
         const std::vector<std::string>& partitions)
      : mode_(mode) {
    dds::LoopbackOptions net;
    net.tag = tag;
    pp_ = std::make_unique<dds::DomainParticipant>(dds::make_loopback_participant(domain, net));
    hb_ = std::make_unique<service::HeartbeatPublisher>(*pp_, "test_driver");
    truth_t_ = std::make_unique<dds::Topic<msg::SimTruth>>(*pp_);
    adc_t_ = std::make_unique<dds::Topic<msg::AdcFrame>>(*pp_);
    dac_t_ = std::make_unique<dds::Topic<msg::DacCommand>>(*pp_);
    ref_t_ = std::make_unique<dds::Topic<msg::Reference>>(*pp_);
    cmd_t_ = std::make_unique<dds::Topic<msg::VoltageCommand>>(*pp_);
    ref_r_ = std::make_unique<dds::DataReader<msg::Reference>>(
        *pp_, *ref_t_, service::stream_qos<msg::Reference>(mode, "").keep_all());
    cmd_r_ = std::make_unique<dds::DataReader<msg::VoltageCommand>>(
        *pp_, *cmd_t_, service::stream_qos<msg::VoltageCommand>(mode, "").keep_all());
    for (const auto& p : partitions) {
      auto& e = parts_[p];
      e.truth = std::make_unique<dds::DataReader<msg::SimTruth>>(
          *pp_, *truth_t_, service::stream_qos<msg::SimTruth>(mode, p).keep_all());
      e.adc = std::make_unique<dds::DataReader<msg::AdcFrame>>(
          *pp_, *adc_t_, service::stream_qos<msg::AdcFrame>(mode, p).keep_all());
      e.dac = std::make_unique<dds::DataReader<msg::DacCommand>>(
          *pp_, *dac_t_, service::stream_qos<msg::DacCommand>(mode, p).keep_all());
    }
  }
  dds::DataReader<msg::SimTruth>& truth_reader(const std::string& p) { return *parts_.at(p).truth; }
  void running() { hb_->set_state(hasel_SERVICE_RUNNING); }
  void drain() {
    for (auto& [p, e] : parts_) {
      for (auto& s : e.truth->take()) bus[p].truth.push_back(s);
      for (auto& s : e.adc->take()) bus[p].adc.push_back(s);
      for (auto& s : e.dac->take()) bus[p].dac.push_back(s);
    }
    for (auto& s : ref_r_->take()) ref.push_back(s);
    for (auto& s : cmd_r_->take()) cmd.push_back(s);
  }
  std::map<std::string, Bus> bus;
  std::vector<msg::Reference> ref;
  std::vector<msg::VoltageCommand> cmd;

 private:
  struct Part {
    std::unique_ptr<dds::DataReader<msg::SimTruth>> truth;
    std::unique_ptr<dds::DataReader<msg::AdcFrame>> adc;
    std::unique_ptr<dds::DataReader<msg::DacCommand>> dac;
  };
  service::Mode mode_;
  std::unique_ptr<dds::DomainParticipant> pp_;
  std::unique_ptr<service::HeartbeatPublisher> hb_;
  std::unique_ptr<dds::Topic<msg::SimTruth>> truth_t_;
  std::unique_ptr<dds::Topic<msg::AdcFrame>> adc_t_;
  std::unique_ptr<dds::Topic<msg::DacCommand>> dac_t_;
  std::unique_ptr<dds::Topic<msg::Reference>> ref_t_;
  std::unique_ptr<dds::Topic<msg::VoltageCommand>> cmd_t_;
  std::unique_ptr<dds::DataReader<msg::Reference>> ref_r_;
  std::unique_ptr<dds::DataReader<msg::VoltageCommand>> cmd_r_;
  std::map<std::string, Part> parts_;
};

/// A set of service processes sharing one config file, domain and tag.
class Procs {
 public:
  Procs(const fs::path& dir, int domain, const std::string& tag)
      : dir_(dir), domain_(domain), tag_(tag) {}
  std::string write_config(const std::string& name, const json& cfg) const {
    const std::string p = (dir_ / (name + ".json")).string();
    std::ofstream(p) << cfg.dump(2);
    return p;
  }
  void spawn(const std::string& name, const std::string& kind, const std::string& cfg_path,
             std::vector<std::string> extra = {},
             const std::vector<std::pair<std::string, std::string>>& env = {}) {
    std::vector<std::string> args;
    if (kind == "recorder") {
      args = {"--domain",   std::to_string(domain_), "--tag", tag_, "--status-ms", "0",
              "--overwrite"};
    } else {
      args = {"--config", cfg_path, "--domain", std::to_string(domain_), "--tag", tag_};
    }
    args.insert(args.end(), extra.begin(), extra.end());
    deploy::ProcessSpec spec;
    spec.name = name;
    spec.exe = kExe.at(kind);
    spec.args = args;
    for (const auto& [k, v] : env) spec.env[k] = v;
    spec.log_file = log(name);
    spec.stop_grace_s = 5;
    children_[name] = std::make_unique<Child>(spec);
  }
  std::string log(const std::string& name) const { return (dir_ / (name + ".log")).string(); }
  Child& child(const std::string& name) { return *children_.at(name); }
  void stop_all() { children_.clear(); }
  std::string logs() const {
    return rig_test::head_of_logs(
        children_, [this](const std::string& n) { return log(n); }, 3000);
  }

 private:
  fs::path dir_;
  int domain_;
  std::string tag_;
  std::map<std::string, std::unique_ptr<Child>> children_;
};

/// Drains the bus until `plant` exits (status) or the timeout.
std::optional<int> run_until_exit(Driver& d, Child& plant, double timeout_s) {
  const int64_t end = service::monotonic_ns() + static_cast<int64_t>(timeout_s * 1e9);
  std::optional<int> st;
  while (service::monotonic_ns() < end) {
    d.drain();
    st = plant.wait(0.005);
    if (st) break;
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  d.drain();
  return st;
}
using rig_test::lockstep_trace;
using rig_test::Trace;

struct Lockstep {
  Trace trace;
  control::Metrics metrics;
  json plant_summary;
};

/// One lockstep rig run of D seconds on `cfg` (dds or iio), metrics from the bus.
Lockstep run_lockstep(const std::string& name, int domain, json cfg, double D,
                      const std::string& part,
                      const std::vector<std::pair<std::string, std::string>>& env = {}) {
  const std::string tag = name + "-" + std::to_string(getpid());
  const fs::path dir = scratch_dir(name);
  cfg["plant_simulator"]["duration_s"] = D;
  cfg["plant_simulator"]["wait_for"] = json::array({"test_driver"});
  cfg["partition"] = part;
  Driver drv(domain, tag, service::Mode::kLockstep, {part});
  Procs procs(dir, domain, tag);
  const std::string cp = procs.write_config("rig", cfg);
  for (const auto& s : kRigServices) procs.spawn(s, s, cp, {}, env);
  EXPECT_TRUE(drv.truth_reader(part).wait_for_writers(1, std::chrono::seconds(30))) << procs.logs();
  drv.running();
  const auto st = run_until_exit(drv, procs.child("plant_simulator"), 240);
  Lockstep out;
  EXPECT_TRUE(st && *st == 0) << procs.logs();
  out.plant_summary = summary_of(procs.log("plant_simulator"));
  for (const auto& s : kRigServices)
    std::cout << "  " << name << " " << s << ": " << summary_of(procs.log(s)).dump() << "\n";
  out.trace = lockstep_trace(drv.bus[part].truth, drv.ref, drv.cmd);
  const auto sf = control::load_scenario_file(cfg["scenario"].get<std::string>());
  control::MetricsConfig mc = sf.config.metrics;
  out.metrics =
      control::compute_metrics({out.trace.t, out.trace.q, out.trace.qr, out.trace.v, out.trace.v},
                               sf.config.reference, {}, mc);
  if (!::testing::Test::HasFailure()) {
    std::error_code ec;
    procs.stop_all();
    fs::remove_all(dir, ec);
  }
  return out;
}

}  // namespace

// The same Fig. 8 scenario (first 2 s) through the DDS device topics and through the IIO
// sysfs backend on a fake tree emulated by the plant simulator, both in lockstep.
// Tolerance: the ADC codes carry exactly the plant's quantised volts (same 16-bit scale), so
// the only difference is the DAC: the iio path quantises the amplifier input to 16 bits over
// 10 V (0.15 mV = 0.15 V at the actuator, < 1e-4 of the 2-5 kV drive), which moves q by far
// less than the 1 um laser noise. Metrics must agree to 2 % (RMS error) / 0.002 (plateau e_r),
// and q to 2 um.
TEST(DeviceBackends, DdsAndIioGiveTheSameTrackingMetrics) {
  const double D = 2.0;
  const fs::path tree = scratch_dir("tree170");
  json iio_cfg = rig_config("rig_emulated.json");
  iio_cfg["iio"]["root"] = "/nonexistent/overridden-by-env";
  const Lockstep dds = run_lockstep("dds170", 170, rig_config("rig_lockstep.json"), D, "sim");
  const Lockstep iio =
      run_lockstep("iio170", 170, iio_cfg, D, "rig", {{"HASEL_IIO_ROOT", tree.string()}});
  ASSERT_EQ(dds.trace.t.size(), static_cast<size_t>(std::llround(D / 1e-3)) + 1);
  ASSERT_EQ(iio.trace.t.size(), dds.trace.t.size());
  double max_dq = 0;
  for (size_t i = 0; i < dds.trace.t.size(); ++i)
    max_dq = std::max(max_dq, std::fabs(dds.trace.q[i] - iio.trace.q[i]));
  std::cout << "  dds: rms " << dds.metrics.rms_error_m * 1e6 << " um, max "
            << dds.metrics.max_abs_error_m * 1e6 << " um, plateau e_r "
            << dds.metrics.max_er_plateau << ", " << dds.plant_summary.value("cycles_per_s", 0.0)
            << " cycles/s\n  iio: rms " << iio.metrics.rms_error_m * 1e6 << " um, max "
            << iio.metrics.max_abs_error_m * 1e6 << " um, plateau e_r "
            << iio.metrics.max_er_plateau << ", " << iio.plant_summary.value("cycles_per_s", 0.0)
            << " cycles/s\n  max |q_dds - q_iio| " << max_dq * 1e6 << " um\n";
  EXPECT_EQ(iio.plant_summary.value("device", ""), "iio");
  EXPECT_NEAR(iio.metrics.rms_error_m, dds.metrics.rms_error_m, 0.02 * dds.metrics.rms_error_m);
  EXPECT_NEAR(iio.metrics.max_abs_error_m, dds.metrics.max_abs_error_m,
              0.02 * dds.metrics.max_abs_error_m);
  EXPECT_NEAR(iio.metrics.max_er_plateau, dds.metrics.max_er_plateau, 0.002);
  EXPECT_LT(max_dq, 2e-6);
  EXPECT_GT(max_dq, 0.0);  // the DAC quantisation is really there
  // The emulated tree is what the ABI says.
  EXPECT_EQ(slurp((tree / "iio:device0" / "name").string()), "hasel-fake-adc\n");
  EXPECT_TRUE(fs::exists(tree / "iio:device1" / "out_voltage0_raw"));
  std::error_code ec;
  if (!::testing::Test::HasFailure()) fs::remove_all(tree, ec);
}

// Real time at 1 kHz through the IIO files: the sensor samples on its own timer, the plant
// emulates the converters on its own; the loop tracks the 0.5 mm plateau.
TEST(DeviceBackends, IioRealtimeTracks) {
  const std::string tag = "rt171-" + std::to_string(getpid());
  const fs::path dir = scratch_dir("rt171");
  json cfg = rig_config("rig_emulated.json");
  cfg["mode"] = "realtime";
  cfg["iio"]["root"] = (dir / "tree").string();
  cfg["plant_simulator"]["duration_s"] = 2.5;
  cfg["plant_simulator"]["wait_for"] = json::array({"test_driver"});
  Driver drv(171, tag, service::Mode::kRealtime, {"rig"});
  Procs procs(dir, 171, tag);
  const std::string cp = procs.write_config("rig", cfg);
  for (const auto& s : kRigServices) procs.spawn(s, s, cp);
  ASSERT_TRUE(drv.truth_reader("rig").wait_for_writers(1, std::chrono::seconds(30)))
      << procs.logs();
  drv.running();
  const auto st = run_until_exit(drv, procs.child("plant_simulator"), 60);
  ASSERT_TRUE(st && *st == 0) << procs.logs();
  for (const auto& s : kRigServices)
    std::cout << "  " << s << ": " << summary_of(procs.log(s)).dump() << "\n";
  const auto& truth = drv.bus["rig"].truth;
  ASSERT_GT(truth.size(), 2400u);
  ASSERT_FALSE(drv.ref.empty());
  const int64_t r0 = drv.ref.front().sample_time_ns;
  double err = 0;
  int n = 0;
  size_t j = 0;
  for (const auto& x : truth) {
    while (j + 1 < drv.ref.size() && drv.ref[j + 1].sample_time_ns <= x.sample_time_ns) ++j;
    const double t = static_cast<double>(x.sample_time_ns - r0) * 1e-9;
    if (t >= 1.0 && t < 1.5) {
      err += std::fabs(x.q_m - drv.ref[j].q_ref_m);
      ++n;
    }
  }
  // 500 ticks in the window when the plant keeps its schedule; on a loaded 2-core machine it
  // re-bases after 20 late periods, so fewer.
  ASSERT_GT(n, 150);
  const double mean_er = err / n / 0.5e-3;
  std::cout << "  iio realtime: mean e_r on the 0.5 mm plateau " << mean_er
            << "; mirrored AdcFrames " << drv.bus["rig"].adc.size() << ", DacCommands "
            << drv.bus["rig"].dac.size() << "\n";
  EXPECT_GT(drv.bus["rig"].adc.size(), 2000u);  // sensor_acquisition mirrors what it read
  EXPECT_GT(drv.bus["rig"].dac.size(), 2000u);  // amplifier_output mirrors what it wrote
  // Tracking needs the schedule: with more than 10 % of the plant's ticks late (other jobs on
  // the 2 shared cores; stalls of tens of ms saturate the amplifier's current limit), the
  // loop's quality says nothing about the IIO path.
  const json ps = summary_of(procs.log("plant_simulator"));
  const double late = ps.value("deadline_misses", 0.0) / std::max(1.0, ps.value("ticks", 1.0));
  if (late > 0.10 && mean_er >= 0.1) {
    GTEST_SKIP() << "machine overloaded: " << late * 100
                 << " % of the plant's ticks late, mean e_r " << mean_er;
  }
  EXPECT_LT(mean_er, 0.1);
  std::error_code ec;
  procs.stop_all();
  if (!::testing::Test::HasFailure()) fs::remove_all(dir, ec);
}

// Two rigs on one domain and discovery tag, in partitions rig_a and rig_b (actuators 0 and 1,
// so the engineering topics stay apart by key): each plant's device and simulation topics are
// seen in its own partition only, none in the other or in the default "sim".
TEST(DevicePartitions, TwoRigsOnOneDomainDoNotSeeEachOther) {
  const std::string tag = "part172-" + std::to_string(getpid());
  const fs::path dir = scratch_dir("part172");
  Driver drv(172, tag, service::Mode::kLockstep, {"rig_a", "rig_b", "sim"});
  Procs procs(dir, 172, tag);
  std::vector<std::string> cfgs;
  for (int r = 0; r < 2; ++r) {
    json cfg = rig_config("rig_lockstep.json");
    cfg["partition"] = r == 0 ? "rig_a" : "rig_b";
    cfg["actuator_id"] = r;
    cfg["plant_simulator"]["duration_s"] = 0.3;
    cfg["plant_simulator"]["wait_for"] = json::array({"test_driver"});
    const std::string cp = procs.write_config(r == 0 ? "a" : "b", cfg);
    for (const auto& s : kRigServices) procs.spawn(s + (r == 0 ? "_a" : "_b"), s, cp);
  }
  ASSERT_TRUE(drv.truth_reader("rig_a").wait_for_writers(1, std::chrono::seconds(30)))
      << procs.logs();
  ASSERT_TRUE(drv.truth_reader("rig_b").wait_for_writers(1, std::chrono::seconds(30)))
      << procs.logs();
  drv.running();
  auto st = run_until_exit(drv, procs.child("plant_simulator_a"), 120);
  ASSERT_TRUE(st && *st == 0) << procs.logs();
  st = run_until_exit(drv, procs.child("plant_simulator_b"), 120);
  ASSERT_TRUE(st && *st == 0) << procs.logs();
  const auto check = [&](const std::string& p, uint32_t act) {
    const Bus& b = drv.bus[p];
    EXPECT_EQ(b.truth.size(), 301u) << p;
    EXPECT_EQ(b.adc.size(), 301u) << p;
    EXPECT_EQ(b.dac.size(), 301u) << p;
    for (const auto& x : b.truth) ASSERT_EQ(x.actuator_id, act) << p;
    for (const auto& x : b.adc) ASSERT_EQ(x.actuator_id, act) << p;
    for (const auto& x : b.dac) ASSERT_EQ(x.actuator_id, act) << p;
  };
  check("rig_a", 0);
  check("rig_b", 1);
  EXPECT_TRUE(drv.bus["sim"].truth.empty());
  EXPECT_TRUE(drv.bus["sim"].adc.empty());
  EXPECT_TRUE(drv.bus["sim"].dac.empty());
  std::cout << "  rig_a: " << drv.bus["rig_a"].adc.size()
            << " frames, rig_b: " << drv.bus["rig_b"].adc.size()
            << " frames, default partition: " << drv.bus["sim"].adc.size() << "\n";
  std::error_code ec;
  procs.stop_all();
  if (!::testing::Test::HasFailure()) fs::remove_all(dir, ec);
}

// Shadow twin: a simulated rig (partition sim, default model) and a shadow plant (partition
// shadow) whose model has a 20 % lower permittivity (eps_r 2.2 -> 1.76); the recorder records
// both partitions; the side-by-side export has q_sim_m, i_sim_A beside the measured q_m, i_A.
// The shadow does not drive the rig (the rig still tracks), and what the model difference
// predicts shows: under the same DAC commands the electrostatic force (~ eps_r) is lower, so
// the twin strokes less, and it holds less charge (C ~ eps_r).
TEST(ShadowTwin, RecordedBesideTheRigAndExportedSideBySide) {
  const double D = 1.5;
  const std::string tag = "shadow173-" + std::to_string(getpid());
  const fs::path dir = scratch_dir("shadow173");
  // The shadow's model: the default rig with eps_r x 0.8, through its scenario.
  json model = json::parse(slurp(kSrc + "/deploy/models/default_rig.json"));
  model["electrical"]["eps_r"] = model["electrical"]["eps_r"].get<double>() * 0.8;
  model["description"] = "default rig, eps_r x 0.8 (shadow twin test)";
  std::ofstream(dir / "weaker.json") << model.dump(2);
  json scen = json::parse(slurp(kSrc + "/deploy/scenarios/fig8_ramps.json"));
  scen["plant"]["model_file"] = (dir / "weaker.json").string();
  scen.erase("controllers");
  std::ofstream(dir / "scenario_shadow.json") << scen.dump(2);

  json rig = rig_config("rig_lockstep.json");
  rig["plant_simulator"]["duration_s"] = D;
  rig["plant_simulator"]["wait_for"] =
      json::array({"test_driver", "plant_simulator-shadow-0", "recorder"});
  json sh = rig_config("shadow.json");
  sh["scenario"] = (dir / "scenario_shadow.json").string();
  sh["plant_simulator"]["duration_s"] = D;

  Driver drv(173, tag, service::Mode::kLockstep, {"sim", "shadow"});
  Procs procs(dir, 173, tag);
  const std::string db = (dir / "rec.db").string();
  procs.spawn("recorder", "recorder", "",
              {"-o", db, "--partition", "sim", "--partition", "shadow"});
  procs.spawn("shadow", "plant_simulator", procs.write_config("shadow", sh));
  const std::string cp = procs.write_config("rig", rig);
  for (const auto& s : kRigServices) procs.spawn(s, s, cp);
  ASSERT_TRUE(drv.truth_reader("sim").wait_for_writers(1, std::chrono::seconds(30)))
      << procs.logs();
  ASSERT_TRUE(drv.truth_reader("shadow").wait_for_writers(1, std::chrono::seconds(30)))
      << procs.logs();
  drv.running();
  auto st = run_until_exit(drv, procs.child("plant_simulator"), 180);
  ASSERT_TRUE(st && *st == 0) << procs.logs();
  st = procs.child("shadow").wait(20);
  ASSERT_TRUE(st && *st == 0) << procs.logs();
  std::cout << "  shadow: " << summary_of(procs.log("shadow")).dump() << "\n";
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  procs.child("recorder").stop();
  ASSERT_EQ(procs.child("recorder").wait(10).value_or(-1), 0) << slurp(procs.log("recorder"));

  // On the bus: the shadow's frames only in "shadow", the rig's only in "sim".
  const size_t n = static_cast<size_t>(std::llround(D / 1e-3)) + 1;
  ASSERT_EQ(drv.bus["sim"].truth.size(), n);
  ASSERT_EQ(drv.bus["shadow"].truth.size(), n);
  ASSERT_EQ(drv.bus["shadow"].adc.size(), n);
  EXPECT_TRUE(drv.bus["shadow"].dac.empty());  // it never drives anything

  recording::ExportOptions o;
  o.shadow = "shadow";
  const auto ex = recording::export_experiment(db, o);
  const io::Experiment& e = ex.experiment;
  EXPECT_EQ(ex.partition, "sim");
  const auto col = [&](const std::string& c) -> const std::vector<double>& {
    const auto it = std::find(e.columns.begin(), e.columns.end(), c);
    EXPECT_NE(it, e.columns.end()) << c;
    return e.values[static_cast<size_t>(it - e.columns.begin())];
  };
  ASSERT_GE(e.rows(), n - 1);
  const auto& q = col("q_m");
  const auto& qt = col("q_true_m");
  const auto& qs = col("q_sim_m");
  const auto& is = col("i_sim_A");
  const auto& vs = col("v_sim_V");
  const auto& v = col("v_V");
  const auto& Q = col("Q_C");
  const auto& Qs = col("Q_sim_C");
  // Same DAC commands (same amplifier model): the applied voltages agree closely (the current
  // limit acts on each model's own capacitance); the weaker twin strokes less.
  double max_dv = 0, sum_q = 0, sum_qs = 0, sum_Q = 0, sum_Qs = 0;
  int plateau = 0;
  for (size_t i = 0; i < e.rows(); ++i) {
    ASSERT_TRUE(std::isfinite(qs[i]) && std::isfinite(is[i])) << i;
    max_dv = std::max(max_dv, std::fabs(v[i] - vs[i]));
    const double t = e.values[0][i];
    if (t >= 1.0 && t < 1.5) {  // 0.5 mm plateau
      sum_q += qt[i];
      sum_qs += qs[i];
      sum_Q += Q[i];
      sum_Qs += Qs[i];
      EXPECT_LT(std::fabs(q[i] - qt[i]), 20e-6);  // measured = rig truth + sensor noise
      ++plateau;
    }
  }
  ASSERT_GT(plateau, 400);
  const double mean_q = sum_q / plateau, mean_qs = sum_qs / plateau;
  std::cout << "  side by side on the 0.5 mm plateau: rig q " << mean_q * 1e6
            << " um, shadow q_sim " << mean_qs * 1e6 << " um (ratio " << mean_qs / mean_q
            << "); max |v_V - v_sim_V| " << max_dv << " V; charge ratio Q_sim/Q " << sum_Qs / sum_Q
            << "; rows " << e.rows() << "\n";
  EXPECT_NEAR(mean_q, 0.5e-3, 0.05e-3);  // the rig tracks (not disturbed by the shadow)
  EXPECT_LT(mean_qs, mean_q - 20e-6);    // less force: less stroke
  EXPECT_LT(sum_Qs / sum_Q, 0.9);        // less capacitance: less charge
  EXPECT_GT(sum_Qs / sum_Q, 0.5);
  EXPECT_LT(max_dv, 100.0);
  // Write it as the CSV the discrepancy workflow reads.
  io::write_experiment(e, (dir / "side_by_side.csv").string());
  const io::Experiment back = io::read_experiment((dir / "side_by_side.csv").string());
  EXPECT_NE(std::find(back.columns.begin(), back.columns.end(), "q_sim_m"), back.columns.end());
  EXPECT_NE(std::find(back.columns.begin(), back.columns.end(), "i_sim_A"), back.columns.end());
  // Without --shadow two partitions are ambiguous only if the shadow is not named.
  EXPECT_THROW(recording::export_experiment(db, {}), recording::RecordingError);
  std::error_code ec;
  procs.stop_all();
  if (!::testing::Test::HasFailure()) fs::remove_all(dir, ec);
}

// Start-up errors of the IIO backend: a missing device names the file (exit 1, after
// startup_timeout_s), a bad backend name names the key (exit 2).
TEST(DeviceBackends, IioStartupErrorsNameFileAndKey) {
  const fs::path dir = scratch_dir("err174");
  Procs procs(dir, 174, "err174-" + std::to_string(getpid()));
  json cfg = rig_config("rig_emulated.json");
  cfg["iio"]["root"] = (dir / "no_tree").string();
  cfg["startup_timeout_s"] = 0.5;
  procs.spawn("sensor", "sensor_acquisition", procs.write_config("missing", cfg));
  json bad = cfg;
  bad["amplifier_output"]["device"] = "spi";
  procs.spawn("amp", "amplifier_output", procs.write_config("bad", bad));
  json bad2 = cfg;
  bad2["iio"]["dac"]["chanel"] = 1;
  procs.spawn("amp2", "amplifier_output", procs.write_config("bad2", bad2));
  EXPECT_EQ(procs.child("sensor").wait(20).value_or(-1), 1);
  EXPECT_EQ(procs.child("amp").wait(20).value_or(-1), 2);
  EXPECT_EQ(procs.child("amp2").wait(20).value_or(-1), 2);
  const std::string s = slurp(procs.log("sensor")), a = slurp(procs.log("amp")),
                    a2 = slurp(procs.log("amp2"));
  EXPECT_NE(s.find((dir / "no_tree" / "iio:device0").string()), std::string::npos) << s;
  EXPECT_NE(s.find("not ready"), std::string::npos) << s;
  EXPECT_NE(a.find("bad.json: amplifier_output.device: expected \"dds\" or \"iio\""),
            std::string::npos)
      << a;
  EXPECT_NE(a2.find("bad2.json: iio.dac.chanel: unknown key"), std::string::npos) << a2;
  // Not the IIO backend's, but the same start-up path: the plant model's tolerance.
  json bad3 = rig_config("rig_lockstep.json");
  bad3["plant_simulator"]["rtol"] = 0.5;
  procs.spawn("plant3", "plant_simulator", procs.write_config("bad3", bad3));
  EXPECT_EQ(procs.child("plant3").wait(20).value_or(-1), 2);
  const std::string p3 = slurp(procs.log("plant3"));
  EXPECT_NE(p3.find("bad3.json: plant_simulator.rtol"), std::string::npos) << p3;
  std::error_code ec;
  procs.stop_all();
  if (!::testing::Test::HasFailure()) fs::remove_all(dir, ec);
}

// The shadow twin beside a real-time rig: it starts with the rig's plant, ticks on its own
// 1 kHz timer with the latest DacCommand of partition sim, publishes in partition shadow only,
// and ends with the rig's plant. Same model as the rig here: the twin follows it closely.
TEST(ShadowTwin, FollowsARealtimeRig) {
  const std::string tag = "shrt175-" + std::to_string(getpid());
  const fs::path dir = scratch_dir("shrt175");
  json rig = rig_config("rig_realtime.json");
  rig["plant_simulator"]["duration_s"] = 2.0;
  rig["plant_simulator"]["wait_for"] = json::array({"test_driver", "plant_simulator-shadow-0"});
  json sh = rig_config("shadow.json");
  sh["mode"] = "realtime";
  sh["plant_simulator"]["duration_s"] = 30.0;  // ends with the rig's plant
  Driver drv(175, tag, service::Mode::kRealtime, {"sim", "shadow"});
  Procs procs(dir, 175, tag);
  procs.spawn("shadow", "plant_simulator", procs.write_config("shadow", sh));
  const std::string cp = procs.write_config("rig", rig);
  for (const auto& s : kRigServices) procs.spawn(s, s, cp);
  ASSERT_TRUE(drv.truth_reader("sim").wait_for_writers(1, std::chrono::seconds(30)))
      << procs.logs();
  ASSERT_TRUE(drv.truth_reader("shadow").wait_for_writers(1, std::chrono::seconds(30)))
      << procs.logs();
  drv.running();
  auto st = run_until_exit(drv, procs.child("plant_simulator"), 60);
  ASSERT_TRUE(st && *st == 0) << procs.logs();
  st = procs.child("shadow").wait(10);
  ASSERT_TRUE(st && *st == 0) << procs.logs();
  std::cout << "  shadow: " << summary_of(procs.log("shadow")).dump() << "\n";
  const auto& rt = drv.bus["sim"].truth;
  const auto& tw = drv.bus["shadow"].truth;
  ASSERT_GT(rt.size(), 1000u);
  ASSERT_GT(tw.size(), 1000u);
  EXPECT_TRUE(drv.bus["shadow"].dac.empty());
  // Nearest previous twin sample for each rig sample on the 0.5 mm plateau (1.0-1.5 s): same
  // model and the same commands; the two clocks differ by the start-up delay and by each
  // one's schedule re-basing on a loaded machine, and the twin hears the DacCommands through
  // keep-last-1, so a starved twin misses some of them (with a CPU hog beside ctest -j2 the
  // mean reached 36 um, max 135 um, in one run of four): compare the median, not the mean or
  // the worst sample.
  double sum_dq = 0, max_dq = 0;
  std::vector<double> dq;
  int n = 0;
  size_t j = 0;
  const int64_t t0 = rt.front().sample_time_ns;
  for (const auto& x : rt) {
    while (j + 1 < tw.size() && tw[j + 1].sample_time_ns <= x.sample_time_ns) ++j;
    const int64_t dt = x.sample_time_ns - t0;
    if (dt < 1'000'000'000 || dt >= 1'500'000'000 || tw[j].sample_time_ns > x.sample_time_ns)
      continue;
    sum_dq += std::fabs(x.q_m - tw[j].q_m);
    dq.push_back(std::fabs(x.q_m - tw[j].q_m));
    max_dq = std::max(max_dq, std::fabs(x.q_m - tw[j].q_m));
    ++n;
  }
  std::cout << "  realtime shadow: " << tw.size()
            << " twin samples; on the 0.5 mm plateau mean |q_rig - q_twin| "
            << (n ? sum_dq / n : 0) * 1e6 << " um, median " << rig_test::median(dq) * 1e6
            << " um, max " << max_dq * 1e6 << " um over " << n << " samples\n";
  ASSERT_GT(n, 150);
  EXPECT_LT(rig_test::median(dq), 25e-6);
  std::error_code ec;
  procs.stop_all();
  if (!::testing::Test::HasFailure()) fs::remove_all(dir, ec);
}

// Observers never stop the loop: the recorder is SIGSTOPped for stall_s seconds in the middle
// of a lockstep Fig. 8 run (domains 176, 177; the unstalled reference on 178). Its readers use
// the observation path (common/dds observer_reader_qos), so the loop's keep-all reliable writers
// never wait for it: the run completes, its trajectory is bit-identical to the unstalled run,
// and the recording misses a stretch of every stream that it counts exactly: for each stream,
// recorded rows + lost (seq gaps) + head (before the first recorded seq) = what the writer
// wrote (the last seq seen by this test's own reliable readers + 1), and the last recorded seq is
// the writer's last (the recorder is resumed before the run ends, so its tail is on the bus).
namespace {

struct Observed {
  Trace trace;
  bool resumed_before_end = true;
  std::map<std::string, size_t> written;  // topic -> samples on the bus
  std::map<std::string, int64_t> rows;    // topic -> rows in the recording
  std::map<std::string, recording::StreamStats> loss;
  double wall_s = 0;  // the plant's wall-clock time for the run, from its summary
};

Observed run_observed(const std::string& name, int domain, double D, double stall_s) {
  const std::string tag = name + "-" + std::to_string(getpid());
  const fs::path dir = scratch_dir(name);
  json cfg = rig_config("rig_lockstep.json");
  cfg["plant_simulator"]["duration_s"] = D;
  cfg["plant_simulator"]["wait_for"] = json::array({"test_driver", "recorder"});
  Driver drv(domain, tag, service::Mode::kLockstep, {"sim"});
  Procs procs(dir, domain, tag);
  const std::string db = (dir / "rec.db").string();
  procs.spawn("recorder", "recorder", "", {"-o", db, "--partition", "sim"});
  const std::string cp = procs.write_config("rig", cfg);
  for (const auto& s : kRigServices) procs.spawn(s, s, cp);
  Observed out;
  EXPECT_TRUE(drv.truth_reader("sim").wait_for_writers(1, std::chrono::seconds(30)))
      << procs.logs();
  drv.running();
  Child& plant = procs.child("plant_simulator");
  Child& rec = procs.child("recorder");
  const int64_t end = service::monotonic_ns() + 400'000'000'000LL;
  int64_t stopped_at = 0;
  bool stalled = false, done_stall = stall_s <= 0;
  std::optional<int> st;
  while (service::monotonic_ns() < end) {
    drv.drain();
    if (!done_stall && !stalled && drv.bus["sim"].truth.size() >= 500) {
      rec.signal(SIGSTOP);
      stalled = true;
      stopped_at = service::monotonic_ns();
    }
    if (stalled && service::monotonic_ns() - stopped_at >= static_cast<int64_t>(stall_s * 1e9)) {
      rec.signal(SIGCONT);
      stalled = false;
      done_stall = true;
      std::cout << "  " << name << ": recorder stalled " << stall_s << " s from tick 500 to tick "
                << drv.bus["sim"].truth.size() << "\n";
    }
    st = plant.wait(0.005);
    if (st) break;
  }
  if (stalled || !done_stall) {
    out.resumed_before_end = false;
    rec.signal(SIGCONT);
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  drv.drain();
  EXPECT_TRUE(st && *st == 0) << procs.logs();
  for (const auto& s : kRigServices) {
    if (s == "plant_simulator") continue;
    const auto rc = procs.child(s).wait(30);
    EXPECT_TRUE(rc && *rc == 0) << s << ":\n" << slurp(procs.log(s));
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  EXPECT_EQ(rec.stop(), 0) << slurp(procs.log("recorder"));
  const json plant_summary = summary_of(procs.log("plant_simulator"));
  std::cout << "  " << name << " plant: " << plant_summary.dump() << "\n";
  out.wall_s = plant_summary.value("wall_s", 0.0);
  out.trace = lockstep_trace(drv.bus["sim"].truth, drv.ref, drv.cmd);
  // What each writer wrote: seq counts from 0, so the last seq on this test's reliable bus + 1
  // (the amplifier's first DacCommand, seq 0, is written before any reader has matched it).
  const auto count = [](const auto& v) {
    uint64_t n = 0;
    for (const auto& x : v) n = std::max<uint64_t>(n, x.seq + 1);
    EXPECT_GE(n, v.size());
    return static_cast<size_t>(n);
  };
  out.written = {{"hasel/sim/truth", count(drv.bus["sim"].truth)},
                 {"hasel/dev/adc_frame", count(drv.bus["sim"].adc)},
                 {"hasel/dev/dac_command", count(drv.bus["sim"].dac)},
                 {"hasel/eng/reference", count(drv.ref)},
                 {"hasel/eng/voltage_command", count(drv.cmd)}};
  recording::RecordingReader r(db);
  for (const auto& [topic, n] : out.written) out.rows[topic] = r.count(topic);
  for (const auto& s : r.losses()) {
    if (!out.written.count(s.topic)) continue;
    EXPECT_FALSE(out.loss.count(s.topic)) << s.topic << ": more than one stream";
    out.loss[s.topic] = s;
  }
  if (!::testing::Test::HasFailure()) {
    std::error_code ec;
    procs.stop_all();
    fs::remove_all(dir, ec);
  }
  return out;
}

void expect_exact_losses(const Observed& o, bool stalled) {
  ASSERT_TRUE(o.resumed_before_end) << "the run ended during the stall: lengthen D";
  for (const auto& [topic, n] : o.written) {
    SCOPED_TRACE(topic);
    ASSERT_TRUE(o.loss.count(topic)) << "no loss row";
    const auto& s = o.loss.at(topic);
    EXPECT_EQ(static_cast<uint64_t>(o.rows.at(topic)), s.received);
    EXPECT_EQ(s.received + s.lost + s.head(), n);
    EXPECT_EQ(s.last_seq + 1, n);  // the tail is recorded
    EXPECT_EQ(s.duplicates, 0u);
    if (stalled) {
      EXPECT_GT(s.lost, 0u) << "the stall cost no data: it tested nothing";
    }
    std::cout << "    " << topic << ": written " << n << ", recorded " << s.received << ", lost "
              << s.lost << " in " << s.gaps << " gaps, head " << s.head() << "\n";
  }
}

}  // namespace

TEST(Observer, StalledRecorderNeverStopsTheLockstepLoop) {
  // 30 s of simulated time (Fig. 8, then its last plateau held). The stalls are fractions of the
  // effect-free run's own wall time, so that they end before the run does on a fast machine
  // (4500 cycles/s: 6.6 s) as on a slow one (2800 cycles/s: 10.7 s); they start at tick 500.
  const double D = 30.0;
  const Observed ref = run_observed("observer178", 178, D, 0);
  ASSERT_FALSE(::testing::Test::HasFailure());
  expect_exact_losses(ref, false);
  const size_t n = static_cast<size_t>(std::llround(D / 1e-3)) + 1;
  ASSERT_EQ(ref.trace.t.size(), n);
  ASSERT_GT(ref.wall_s, 2.0) << "the plant's summary has no plausible wall_s";
  for (const auto& [name, domain, fraction] :
       {std::tuple{"observer176", 176, 0.2}, std::tuple{"observer177", 177, 0.4}}) {
    SCOPED_TRACE(name);
    const Observed o = run_observed(name, domain, D, fraction * ref.wall_s);
    ASSERT_EQ(o.trace.t.size(), n);
    EXPECT_EQ(o.trace.q, ref.trace.q);  // bit-identical trajectory: the loop never waited
    EXPECT_EQ(o.trace.v, ref.trace.v);
    expect_exact_losses(o, true);
  }
}
