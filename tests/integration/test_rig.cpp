// The distributed rig: the five service executables spawned as child processes, observed by
// this test process through DDS (it subscribes to the topics itself and joins the lockstep
// start as the peer "test_driver"). Loopback only (make_loopback_participant), one domain id
// and discovery tag per test:
//   150 lockstep Fig. 8 vs run_closed_loop     151-152 determinism (two runs, same seed)
//   153 realtime 1 kHz                          154 kill -9 controller -> amplifier to 0 V
//   155 disturbance Fig. 11 (IA)                156 dead peer -> plant exits with an error
//   169 kill -9 plant -> its peers exit non-zero naming it
#include <gtest/gtest.h>
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>
#include <vector>

#include "hasel/control/config_files.hpp"
#include "hasel/dds/dds.hpp"
#include "hasel/deploy/process.hpp"
#include "hasel/service/runtime.hpp"
#include "lockstep_trace.hpp"
#include "stream_reader.hpp"

namespace fs = std::filesystem;
using nlohmann::json;
using namespace hasel;

namespace {

const std::string kSrc = HASEL_SOURCE_DIR;

struct Exe {
  const char* kind;
  const char* path;
};
const Exe kPeers[] = {{"reference_generator", HASEL_REFERENCE_GENERATOR_EXE},
                      {"sensor_acquisition", HASEL_SENSOR_ACQUISITION_EXE},
                      {"controller", HASEL_CONTROLLER_EXE},
                      {"amplifier_output", HASEL_AMPLIFIER_OUTPUT_EXE}};
const char* kPlantExe = HASEL_PLANT_SIMULATOR_EXE;

// The services: stdout + stderr into a log; SIGTERM, then SIGKILL after 3 s, on destruction.
using Child = deploy::ChildProcess;

std::string slurp(const std::string& path) { return deploy::read_file(path); }

json summary_of(const std::string& log) { return deploy::summary_in_log(log); }

// What the test records from the bus.
struct Recording {
  std::vector<msg::SimTruth> truth;
  std::vector<msg::Reference> ref;
  std::vector<msg::VoltageCommand> cmd;
  std::vector<msg::DacCommand> dac;
  std::vector<msg::Measurement> meas;
  std::vector<msg::ControllerStatus> cstatus;
  std::vector<msg::AmplifierStatus> astatus;
  std::vector<msg::LoadEvent> loads;
};

class Rig {
 public:
  // cfg: a deploy/services file, already modified by the test.
  Rig(const std::string& name, int domain, json cfg) : name_(name), domain_(domain) {
    tag_ = name + "-" + std::to_string(getpid());
    dir_ = (fs::temp_directory_path() / ("hasel_it_" + tag_)).string();
    fs::create_directories(dir_);
    cfg["plant_simulator"]["wait_for"] = json::array({"test_driver"});
    cfg_path_ = dir_ + "/rig.json";
    std::ofstream(cfg_path_) << cfg.dump(2);
    mode_ = service::Mode::kLockstep;
    if (cfg.value("mode", "lockstep") == "realtime") mode_ = service::Mode::kRealtime;
    dds::LoopbackOptions net;
    net.tag = tag_;
    pp_ = std::make_unique<dds::DomainParticipant>(dds::make_loopback_participant(domain, net));
    hb_ = std::make_unique<service::HeartbeatPublisher>(*pp_, "test_driver");
    truth_r_.open(*pp_, mode_, "sim");
    ref_r_.open(*pp_, mode_, "sim");
    cmd_r_.open(*pp_, mode_, "sim");
    dac_r_.open(*pp_, mode_, "sim");
    meas_r_.open(*pp_, mode_, "sim");
    cst_t_ = std::make_unique<dds::Topic<msg::ControllerStatus>>(*pp_);
    cst_r_ = std::make_unique<dds::DataReader<msg::ControllerStatus>>(
        *pp_, *cst_t_, dds::recorder_reader_qos(dds::Profile::kStatus));
    ast_t_ = std::make_unique<dds::Topic<msg::AmplifierStatus>>(*pp_);
    ast_r_ = std::make_unique<dds::DataReader<msg::AmplifierStatus>>(
        *pp_, *ast_t_, dds::recorder_reader_qos(dds::Profile::kStatus));
    load_t_ = std::make_unique<dds::Topic<msg::LoadEvent>>(*pp_);
    load_r_ = std::make_unique<dds::DataReader<msg::LoadEvent>>(*pp_, *load_t_);
    for (const auto& p : kPeers) children_[p.kind] = spawn(p.kind, p.path);
    children_["plant_simulator"] = spawn("plant_simulator", kPlantExe);
  }

  ~Rig() {
    children_.clear();  // SIGTERM / SIGKILL
    std::error_code ec;
    if (!::testing::Test::HasFailure()) fs::remove_all(dir_, ec);
  }

  std::string log(const std::string& kind) const { return dir_ + "/" + kind + ".log"; }
  Child& child(const std::string& kind) { return *children_.at(kind); }

  /// Publishes hasel/sys/estop as the test driver (latched = stop, false = release).
  /// Creates the e-stop writer and waits until the amplifier's reader matched it (a writer
  /// created at the moment of the stop would first have to be discovered: ~10 ms).
  void prepare_estop() {
    estop_t_ = std::make_unique<dds::Topic<msg::EStop>>(*pp_);
    estop_w_ = std::make_unique<dds::DataWriter<msg::EStop>>(*pp_, *estop_t_);
    const int64_t end = service::monotonic_ns() + 30'000'000'000LL;
    while (estop_w_->matched_readers() < 1 && service::monotonic_ns() < end) usleep(2000);
    ASSERT_GE(estop_w_->matched_readers(), 1u) << "the amplifier has no EStop reader";
  }
  void publish_estop(bool latched, const std::string& reason) {
    msg::EStop e{};
    e.seq = estop_seq_++;
    e.sample_time_ns = e.source_time_ns = service::realtime_ns();
    dds::set_string(e.source, "test_driver");
    e.actuator_id = hasel_ALL_ACTUATORS;
    e.latched = latched;
    dds::set_string(e.reason, reason);
    estop_w_->write(e);
  }

  /// Waits for the data writers, then says RUNNING (the plant starts its clock).
  void join(double timeout_s = 30) {
    const auto t = std::chrono::milliseconds(static_cast<int64_t>(timeout_s * 1000));
    ASSERT_TRUE(truth_r_.reader->wait_for_writers(1, t)) << "no SimTruth writer";
    ASSERT_TRUE(ref_r_.reader->wait_for_writers(1, t)) << "no Reference writer";
    ASSERT_TRUE(cmd_r_.reader->wait_for_writers(1, t)) << "no VoltageCommand writer";
    ASSERT_TRUE(dac_r_.reader->wait_for_writers(1, t)) << "no DacCommand writer";
    ASSERT_TRUE(meas_r_.reader->wait_for_writers(1, t)) << "no Measurement writer";
    hb_->set_state(hasel_SERVICE_RUNNING);
  }

  void drain() {
    truth_r_.take_into(rec.truth);
    ref_r_.take_into(rec.ref);
    cmd_r_.take_into(rec.cmd);
    dac_r_.take_into(rec.dac);
    meas_r_.take_into(rec.meas);
    for (auto& s : cst_r_->take()) rec.cstatus.push_back(s);
    for (auto& s : ast_r_->take()) rec.astatus.push_back(s);
    for (auto& s : load_r_->take()) rec.loads.push_back(s);
  }

  /// Records until the plant exits (its status) or the timeout (nullopt).
  std::optional<int> run_until_plant_exits(double timeout_s,
                                           const std::function<void()>& each = nullptr) {
    const int64_t end = service::monotonic_ns() + static_cast<int64_t>(timeout_s * 1e9);
    std::optional<int> st;
    while (service::monotonic_ns() < end) {
      drain();
      if (each) each();
      st = child("plant_simulator").wait(0.005);
      if (st) break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    drain();
    return st;
  }

  Recording rec;
  service::Mode mode_;

 private:
  std::unique_ptr<Child> spawn(const std::string& kind, const char* exe) {
    return std::make_unique<Child>(exe,
                                   std::vector<std::string>{"--config", cfg_path_, "--domain",
                                                            std::to_string(domain_), "--tag", tag_},
                                   log(kind));
  }

  std::string name_, tag_, dir_, cfg_path_;
  int domain_;
  std::unique_ptr<dds::DomainParticipant> pp_;
  std::unique_ptr<service::HeartbeatPublisher> hb_;
  rig_test::StreamReader<msg::SimTruth> truth_r_;
  rig_test::StreamReader<msg::Reference> ref_r_;
  rig_test::StreamReader<msg::VoltageCommand> cmd_r_;
  rig_test::StreamReader<msg::DacCommand> dac_r_;
  rig_test::StreamReader<msg::Measurement> meas_r_;
  std::unique_ptr<dds::Topic<msg::ControllerStatus>> cst_t_;
  std::unique_ptr<dds::DataReader<msg::ControllerStatus>> cst_r_;
  std::unique_ptr<dds::Topic<msg::AmplifierStatus>> ast_t_;
  std::unique_ptr<dds::DataReader<msg::AmplifierStatus>> ast_r_;
  std::unique_ptr<dds::Topic<msg::LoadEvent>> load_t_;
  std::unique_ptr<dds::DataReader<msg::LoadEvent>> load_r_;
  std::map<std::string, std::unique_ptr<Child>> children_;
  std::unique_ptr<dds::Topic<msg::EStop>> estop_t_;
  std::unique_ptr<dds::DataWriter<msg::EStop>> estop_w_;
  uint64_t estop_seq_ = 0;
};

json rig_config(const std::string& file) {
  const std::string dir = kSrc + "/deploy/services/";
  json j = json::parse(slurp(dir + file));
  j["scenario"] = fs::absolute(dir + j["scenario"].get<std::string>()).lexically_normal().string();
  j["controller_file"] =
      fs::absolute(dir + j["controller_file"].get<std::string>()).lexically_normal().string();
  return j;
}

using rig_test::median;
using rig_test::Trace;
Trace lockstep_trace(const Recording& r) { return rig_test::lockstep_trace(r.truth, r.ref, r.cmd); }

control::ClosedLoopConfig in_process(const json& cfg, double duration_s) {
  auto sf = control::load_scenario_file(cfg["scenario"].get<std::string>());
  auto cf = control::load_controller_file(cfg["controller_file"].get<std::string>());
  auto c = control::with_controller(sf.config, cf);
  c.duration_s = duration_s;
  return c;
}

void print_figures(Rig& rig) {
  for (const char* k : {"plant_simulator", "controller", "sensor_acquisition", "amplifier_output",
                        "reference_generator"}) {
    std::cout << "  " << k << ": " << summary_of(rig.log(k)).dump() << "\n";
  }
}

}  // namespace

// (a) Five processes in lockstep on the (shortened) Fig. 8 ramps == the in-process runner.
TEST(Rig, LockstepFig8MatchesInProcessRunner) {
  const double D = 2.0;  // approach, 0.5 mm plateau, half of the ramp to 3 mm
  json cfg = rig_config("rig_lockstep.json");
  cfg["plant_simulator"]["duration_s"] = D;
  Rig rig("fig8", 150, cfg);
  rig.join();
  const auto st = rig.run_until_plant_exits(120);
  ASSERT_TRUE(st.has_value()) << "plant did not finish";
  ASSERT_EQ(*st, 0) << slurp(rig.log("plant_simulator"));
  print_figures(rig);
  // The rig's plant integrates at its section's rtol (1e-4), the in-process runner at the
  // scenario's (1e-6): the comparison below bounds what the looser tolerance costs.
  EXPECT_EQ(summary_of(rig.log("plant_simulator")).value("rtol", 0.0),
            cfg["plant_simulator"]["rtol"].get<double>());
  const Trace tr = lockstep_trace(rig.rec);
  const auto ref_cfg = in_process(cfg, D);
  ASSERT_EQ(tr.t.size(), static_cast<size_t>(std::llround(D / 1e-3)) + 1);
  const auto ip = control::run_closed_loop(ref_cfg);
  ASSERT_FALSE(ip.failed) << ip.error;
  ASSERT_EQ(ip.rows.size(), tr.t.size());
  const auto m = control::compute_metrics({tr.t, tr.q, tr.qr, tr.v, tr.v}, ref_cfg.reference, {},
                                          ref_cfg.metrics);
  double max_dq = 0;
  for (size_t i = 0; i < tr.t.size(); ++i) {
    EXPECT_NEAR(tr.qr[i], ip.rows[i].q_ref_m, 1e-12);
    max_dq = std::max(max_dq, std::fabs(tr.q[i] - ip.rows[i].q_m));
  }
  std::cout << "  DDS: rms " << m.rms_error_m * 1e6 << " um, max " << m.max_abs_error_m * 1e6
            << " um, max e_r plateau " << m.max_er_plateau << "; in-process: rms "
            << ip.metrics.rms_error_m * 1e6 << " um, max " << ip.metrics.max_abs_error_m * 1e6
            << " um, e_r " << ip.metrics.max_er_plateau << "; max |q_dds - q_ip| " << max_dq * 1e6
            << " um\n";
  EXPECT_LT(max_dq, 10e-6);  // ADC quantisation (0.3 um) is the only modelled difference
  EXPECT_NEAR(m.rms_error_m, ip.metrics.rms_error_m, 0.1 * ip.metrics.rms_error_m + 1e-6);
  EXPECT_NEAR(m.max_er_plateau, ip.metrics.max_er_plateau, 0.01);
  ASSERT_FALSE(m.plateaus.empty());
  EXPECT_LT(m.plateaus[0].max_er, 0.05);
}

// (b) Same seed -> bit-identical outputs.
TEST(Rig, LockstepSameSeedIsDeterministic) {
  json cfg = rig_config("rig_lockstep.json");
  cfg["plant_simulator"]["duration_s"] = 0.4;
  std::vector<Recording> runs;
  for (int i = 0; i < 2; ++i) {
    Rig rig("det" + std::to_string(i), 151 + i, cfg);
    rig.join();
    const auto st = rig.run_until_plant_exits(90);
    ASSERT_TRUE(st && *st == 0) << slurp(rig.log("plant_simulator"));
    runs.push_back(rig.rec);
  }
  // Sample k of every stream is tick k of the run (a missed or extra sample shows as a tick
  // mismatch, not as a difference in the physics). Arrival order is not part of the run:
  // Cyclone may deliver a reliable writer's samples out of order while a newly matched reader
  // catches up (under load the test saw SimTruth ticks 0 2 3 1 ..), so sort by sample time.
  int out_of_order = 0;
  const auto by_time = [&](auto& v) {
    for (size_t i = 1; i < v.size(); ++i)
      out_of_order += v[i].sample_time_ns < v[i - 1].sample_time_ns;
    std::stable_sort(v.begin(), v.end(), [](const auto& a, const auto& b) {
      return a.sample_time_ns < b.sample_time_ns;
    });
  };
  for (auto& r : runs) {
    by_time(r.truth);
    by_time(r.cmd);
    by_time(r.meas);
    by_time(r.dac);
  }
  std::cout << "  samples delivered out of order (sorted by sample time): " << out_of_order << "\n";
  const auto ticks_of = [](size_t run, const char* name, const auto& v) {
    std::vector<int64_t> t;
    for (const auto& x : v) t.push_back(x.sample_time_ns / 1'000'000);
    std::ostringstream o;
    o << name << " of run " << run << ": " << v.size() << " samples, ticks";
    for (size_t i = 0; i < std::min<size_t>(t.size(), 4); ++i) o << " " << t[i];
    o << " ..";
    for (size_t i = t.size() > 2 ? t.size() - 2 : 0; i < t.size(); ++i) o << " " << t[i];
    return std::make_pair(t, o.str());
  };
  for (size_t k = 0; k < runs.size(); ++k) {
    const Recording& r = runs[k];
    for (const auto& [t, what] : {ticks_of(k, "truth", r.truth), ticks_of(k, "cmd", r.cmd),
                                  ticks_of(k, "meas", r.meas), ticks_of(k, "dac", r.dac)}) {
      ASSERT_EQ(t.size(), 401u) << what;
      for (size_t i = 0; i < t.size(); ++i) ASSERT_EQ(t[i], static_cast<int64_t>(i)) << what;
    }
  }
  for (size_t i = 0; i < runs[0].truth.size(); ++i) {
    ASSERT_EQ(runs[0].truth[i].q_m, runs[1].truth[i].q_m) << "tick " << i;
    ASSERT_EQ(runs[0].truth[i].Q_C, runs[1].truth[i].Q_C) << "tick " << i;
    ASSERT_EQ(runs[0].cmd[i].v_cmd_V, runs[1].cmd[i].v_cmd_V) << "tick " << i;
    ASSERT_EQ(runs[0].meas[i].q_m, runs[1].meas[i].q_m) << "tick " << i;
    ASSERT_EQ(runs[0].dac[i].dac_V, runs[1].dac[i].dac_V) << "tick " << i;
  }
}

// (c) Real time at 1 kHz: tracks the 0.5 mm plateau; latency and deadline misses reported.
TEST(Rig, RealtimeTracksAndReportsDeadlines) {
  json cfg = rig_config("rig_realtime.json");
  cfg["plant_simulator"]["duration_s"] = 3.0;
  Rig rig("rt", 153, cfg);
  rig.join();
  const auto st = rig.run_until_plant_exits(60);
  ASSERT_TRUE(st && *st == 0) << slurp(rig.log("plant_simulator"));
  print_figures(rig);
  const auto& R = rig.rec;
  ASSERT_GT(R.truth.size(), 2900u);
  ASSERT_FALSE(R.ref.empty());
  // Reference time: its own clock starts at its first sample.
  const int64_t r0 = R.ref.front().sample_time_ns;
  double err = 0;
  int n = 0;
  size_t j = 0;
  for (const auto& x : R.truth) {
    while (j + 1 < R.ref.size() && R.ref[j + 1].sample_time_ns <= x.sample_time_ns) ++j;
    const double tr = static_cast<double>(x.sample_time_ns - r0) * 1e-9;
    if (tr >= 1.0 && tr < 1.5) {  // the 0.5 mm plateau after 0.5 s of settling
      err += std::fabs(x.q_m - R.ref[j].q_ref_m);
      ++n;
    }
  }
  ASSERT_GT(n, 300);
  const double mean_er = err / n / 0.5e-3;
  std::cout << "  realtime: mean e_r on the 0.5 mm plateau " << mean_er << "\n";
  EXPECT_LT(mean_er, 0.1);
  ASSERT_FALSE(R.cstatus.empty());
  const auto& s = R.cstatus.back();
  std::cout << "  controller status: deadline misses " << s.deadline_misses << ", latency p50 "
            << s.latency_p50_ns / 1e3 << " us, p99 " << s.latency_p99_ns / 1e3 << " us, max "
            << s.latency_max_ns / 1e3 << " us\n";
  EXPECT_GT(s.latency_p50_ns, 0);
  EXPECT_GE(s.latency_max_ns, s.latency_p99_ns);
  const json ps = summary_of(rig.log("plant_simulator"));
  ASSERT_TRUE(ps.contains("deadline_misses")) << ps.dump();
  ASSERT_TRUE(ps["adc_to_dac"].contains("p99_us"));
}

// (d) kill -9 the controller: the amplifier's output reaches 0 V within 10 control periods.
TEST(Rig, KilledControllerDrivesAmplifierToZero) {
  json cfg = rig_config("rig_realtime.json");
  cfg["plant_simulator"]["duration_s"] = 3.0;
  Rig rig("kill", 154, cfg);
  rig.join();
  int64_t killed_at = 0;
  const auto st = rig.run_until_plant_exits(60, [&] {
    if (killed_at == 0 && rig.rec.truth.size() > 1500) {
      killed_at = service::realtime_ns();
      rig.child("controller").stop(SIGKILL, 5);
    }
  });
  ASSERT_TRUE(st && *st == 0) << slurp(rig.log("plant_simulator"));
  ASSERT_GT(killed_at, 0);
  double before = 0;
  int64_t zero_at = 0;
  for (const auto& d : rig.rec.dac) {
    if (d.sample_time_ns <= killed_at) {
      before = d.dac_V;
    } else if (d.dac_V == 0.0) {
      zero_at = d.sample_time_ns;
      break;
    }
  }
  ASSERT_GT(before, 0.05) << "amplifier not driving before the kill";
  ASSERT_GT(zero_at, 0) << "never reached 0 V";
  const double ms = static_cast<double>(zero_at - killed_at) * 1e-6;
  std::cout << "  kill -9 -> DAC 0 V after " << ms << " ms (from " << before * 1000 << " V)\n";
  EXPECT_LT(ms, 10.0);
  bool watchdog = false;
  for (const auto& a : rig.rec.astatus)
    watchdog |= a.state == hasel_AMPLIFIER_WATCHDOG && a.watchdog_trips > 0;
  EXPECT_TRUE(watchdog) << "AmplifierStatus never reported WATCHDOG";
}

// A controller stalled for 60 ms on the 0.5 mm plateau (SIGSTOP / SIGCONT: a scheduling
// hiccup, not a crash): the amplifier's watchdog ramps the output down meanwhile, and after the
// resume the loop returns to the plateau without a kick (the controller's re-approach from the
// measured stroke; without it the stroke overshot to 1.06 mm).
TEST(Rig, StalledControllerRecoversWithoutRunaway) {
  json cfg = rig_config("rig_realtime.json");
  cfg["plant_simulator"]["duration_s"] = 2.0;
  Rig rig("stall", 159, cfg);
  rig.join();
  int64_t stopped_at = 0, resumed_at = 0;
  const auto st = rig.run_until_plant_exits(60, [&] {
    if (stopped_at == 0 && rig.rec.truth.size() > 600) {
      stopped_at = service::realtime_ns();
      rig.child("controller").signal(SIGSTOP);
    } else if (stopped_at && !resumed_at && service::realtime_ns() - stopped_at > 60'000'000) {
      resumed_at = service::realtime_ns();
      rig.child("controller").signal(SIGCONT);
    }
  });
  ASSERT_TRUE(st && *st == 0) << slurp(rig.log("plant_simulator"));
  ASSERT_GT(resumed_at, 0);
  const auto& R = rig.rec;
  const int64_t r0 = R.ref.front().sample_time_ns;
  std::size_t j = 0;
  double q_max = 0, q_min = 1, err_late = 0;
  int n_late = 0;
  std::vector<double> e_late;
  for (const auto& x : R.truth) {
    while (j + 1 < R.ref.size() && R.ref[j + 1].sample_time_ns <= x.sample_time_ns) ++j;
    const double tr = static_cast<double>(x.sample_time_ns - r0) * 1e-9;
    if (x.sample_time_ns < stopped_at || tr >= 1.45) continue;  // the plateau ends at 1.5 s
    q_max = std::max(q_max, x.q_m);
    q_min = std::min(q_min, x.q_m);
    if (static_cast<double>(x.sample_time_ns - resumed_at) * 1e-9 > 0.3) {
      err_late += std::fabs(x.q_m - R.ref[j].q_ref_m);
      e_late.push_back(std::fabs(x.q_m - R.ref[j].q_ref_m));
      ++n_late;
    }
  }
  std::cout << "  stall " << (resumed_at - stopped_at) * 1e-6
            << " ms at t = " << (stopped_at - r0) * 1e-9 << " s on the 0.5 mm plateau: q between "
            << q_min * 1e3 << " and " << q_max * 1e3
            << " mm until the ramp; mean |e| from 0.3 s after the resume "
            << (n_late ? err_late / n_late * 1e6 : -1) << " um, median " << median(e_late) * 1e6
            << " um (" << n_late << " samples); controller "
            << summary_of(rig.log("controller")).dump() << "\n";
  bool watchdog = false;
  for (const auto& a : R.astatus) watchdog |= a.watchdog_trips > 0;
  EXPECT_TRUE(watchdog) << "the stall did not trip the watchdog: the test does not exercise it";
  EXPECT_LT(q_min, 0.4e-3) << "the stroke did not drop during the stall";
  EXPECT_LT(q_max, 0.65e-3) << "overshot after the stall (1.06 mm without the re-approach)";
  // (under load the driver sees the samples late, so the stall may start later than 0.6 s)
  ASSERT_GT(n_late, 100) << "the stall ended too close to the ramp at 1.5 s";
  // The median: on a loaded machine later scheduling hiccups trip the watchdog again and
  // again (26 trips in one run), each a dip of its own that is not the stall's recovery.
  EXPECT_LT(median(e_late), 0.1 * 0.5e-3) << "did not return to the 0.5 mm plateau";
}

// The latched e-stop, raised through the hasel/sys/estop topic or by SIGUSR1 to the amplifier:
// the DAC reaches 0 V within 10 control periods and stays there to the end of the run although
// the controller keeps commanding and the raiser releases its latch; AmplifierStatus says ESTOP.
void check_estop_latches(const char* name, int domain, bool by_signal) {
  json cfg = rig_config("rig_realtime.json");
  cfg["plant_simulator"]["duration_s"] = 3.0;
  Rig rig(name, domain, cfg);
  if (!by_signal) rig.prepare_estop();
  rig.join();
  int64_t raised_at = 0;
  bool released = false;
  const auto st = rig.run_until_plant_exits(60, [&] {
    // By the plant's sample time, not by a count of received samples: under load the test's
    // reader sees samples late or not at all, and a count reached late left < 0.5 s of the run.
    if (raised_at == 0 && !rig.rec.truth.empty() &&
        rig.rec.truth.back().sample_time_ns - rig.rec.truth.front().sample_time_ns >
            1'200'000'000) {
      raised_at = service::realtime_ns();
      if (by_signal)
        rig.child("amplifier_output").signal(SIGUSR1);
      else
        rig.publish_estop(true, "integration test");
    }
    if (!by_signal && raised_at != 0 && !released &&
        service::realtime_ns() - raised_at > 500'000'000) {
      rig.publish_estop(false, "integration test releases");  // must not re-arm the output
      released = true;
    }
  });
  ASSERT_TRUE(st && *st == 0) << slurp(rig.log("plant_simulator"));
  ASSERT_GT(raised_at, 0);
  double before = 0;
  int64_t zero_at = 0;
  size_t after = 0, nonzero_after = 0;
  for (const auto& d : rig.rec.dac) {
    if (d.sample_time_ns <= raised_at) {
      before = d.dac_V;
    } else {
      if (zero_at == 0 && d.dac_V == 0.0) zero_at = d.sample_time_ns;
      if (zero_at != 0) {
        ++after;
        if (d.dac_V != 0.0) ++nonzero_after;
      }
    }
  }
  ASSERT_GT(before, 0.05) << "amplifier not driving before the e-stop";
  ASSERT_GT(zero_at, 0) << "never reached 0 V";
  const double ms = static_cast<double>(zero_at - raised_at) * 1e-6;
  std::cout << "  e-stop (" << (by_signal ? "SIGUSR1" : "topic") << ") -> DAC 0 V after " << ms
            << " ms; " << after << " DAC samples after it, " << nonzero_after << " non-zero\n";
  EXPECT_LT(ms, 10.0);
  EXPECT_GT(after, 500u) << "the run should go on for > 0.5 s after the e-stop";
  EXPECT_EQ(nonzero_after, 0u) << "the e-stop did not stay latched";
  size_t commands_after = 0;
  for (const auto& c : rig.rec.cmd)
    commands_after += c.sample_time_ns > zero_at && c.v_cmd_V > 50.0;
  EXPECT_GT(commands_after, 100u)
      << "the controller should still be commanding (the latch, not it, holds 0 V)";
  bool estop_status = false;
  for (const auto& a : rig.rec.astatus) estop_status |= a.state == hasel_AMPLIFIER_ESTOP;
  EXPECT_TRUE(estop_status) << "AmplifierStatus never reported ESTOP";
}

TEST(Rig, EStopTopicLatchesZeroOutput) { check_estop_latches("estop-topic", 157, false); }
TEST(Rig, EStopSignalLatchesZeroOutput) { check_estop_latches("estop-usr1", 158, true); }

// (e) Fig. 11 through DDS: the integral action rejects the +100 g load change.
TEST(Rig, DisturbanceRejectedByIntegralAction) {
  const double D = 3.3;  // the step at 2 s and 1.3 s of recovery
  json cfg = rig_config("rig_disturbance.json");
  cfg["plant_simulator"]["duration_s"] = D;
  Rig rig("dist", 155, cfg);
  rig.join();
  const auto st = rig.run_until_plant_exits(150);
  ASSERT_TRUE(st && *st == 0) << slurp(rig.log("plant_simulator"));
  print_figures(rig);
  ASSERT_EQ(rig.rec.loads.size(), 1u);
  EXPECT_NEAR(rig.rec.loads[0].new_mass_kg, 0.3, 1e-12);
  const Trace tr = lockstep_trace(rig.rec);
  const auto ref_cfg = in_process(cfg, D);
  std::vector<std::pair<double, double>> loads{{2.0, 0.3}};
  const auto m = control::compute_metrics({tr.t, tr.q, tr.qr, tr.v, tr.v}, ref_cfg.reference, loads,
                                          ref_cfg.metrics);
  const auto ip = control::run_closed_loop(ref_cfg);
  ASSERT_EQ(m.loads.size(), 1u);
  ASSERT_FALSE(ip.metrics.loads.empty());
  std::cout << "  DDS: peak " << m.loads[0].peak_deviation_m * 1e6 << " um, recovery "
            << m.loads[0].recovery_s << " s, ss error " << m.loads[0].ss_error_m * 1e6
            << " um; in-process: peak " << ip.metrics.loads[0].peak_deviation_m * 1e6
            << " um, recovery " << ip.metrics.loads[0].recovery_s << " s\n";
  EXPECT_GE(m.loads[0].recovery_s, 0.0);
  EXPECT_LT(m.loads[0].recovery_s, 1.0);
  EXPECT_LT(std::fabs(m.loads[0].ss_error_m), 0.02 * 2e-3);
  EXPECT_NEAR(m.loads[0].peak_deviation_m, ip.metrics.loads[0].peak_deviation_m,
              0.1 * ip.metrics.loads[0].peak_deviation_m + 2e-6);
}

// A dead peer ends a lockstep run with a clear error (no hang).
TEST(Rig, DeadPeerEndsLockstepRunWithError) {
  json cfg = rig_config("rig_lockstep.json");
  cfg["plant_simulator"]["duration_s"] = 5.0;
  cfg["peer_timeout_s"] = 1.0;
  Rig rig("dead", 156, cfg);
  rig.join();
  const auto st = rig.run_until_plant_exits(60, [&] {
    static bool done = false;
    if (!done && rig.rec.truth.size() > 50) {
      done = true;
      rig.child("controller").stop(SIGKILL, 5);
    }
  });
  ASSERT_TRUE(st.has_value()) << "plant hung";
  EXPECT_EQ(*st, 3);
  const std::string log = slurp(rig.log("plant_simulator"));
  EXPECT_NE(log.find("controller-0"), std::string::npos) << log;
  EXPECT_NE(log.find("peer timeout"), std::string::npos) << log;
}

// Peers end honestly: the plant killed with -9 sends no STOPPING heartbeat; once its liveliness
// lease ends, each of its peers prints its summary, then exits 3 naming it (not "run ended
// normally", rc 0).
TEST(Rig, PeersOfAKilledPlantExitNonZeroNamingIt) {
  json cfg = rig_config("rig_lockstep.json");
  cfg["plant_simulator"]["duration_s"] = 5.0;
  Rig rig("plantkill", 169, cfg);
  rig.join();
  bool killed = false;
  const auto st = rig.run_until_plant_exits(60, [&] {
    if (!killed && rig.rec.truth.size() > 50) {
      killed = true;
      rig.child("plant_simulator").stop(SIGKILL, 5);
    }
  });
  ASSERT_TRUE(killed && st.has_value());
  for (const auto& p : kPeers) {
    SCOPED_TRACE(p.kind);
    const auto rc = rig.child(p.kind).wait(60);
    ASSERT_TRUE(rc.has_value()) << "still running 60 s after the plant died";
    EXPECT_NE(*rc, 0);
    EXPECT_EQ(*rc, 3);
    const std::string log = slurp(rig.log(p.kind));
    // "<instance>: peer plant_simulator-0 died (why)", after the summary: what the service
    // measured is not lost with its peer.
    const auto died = log.find("peer plant_simulator-0 died (");
    EXPECT_NE(died, std::string::npos) << log;
    const auto summary = log.find(" summary {");
    EXPECT_NE(summary, std::string::npos) << log;
    EXPECT_LT(summary, died) << log;
  }
}
