// Composed services (hasel container, services/container): the same lockstep rig as five
// processes and as components of one `hasel container` process, observed by this test process
// through DDS (it joins the lockstep start as the peer "test_driver"). Loopback only, one
// domain id and discovery tag per run:
//   90-91 Fig. 8 lockstep multi-process vs container: bit-identical traces
//   92    a component that fails stops the container (its status, naming it), the others
//         through their exit paths (the amplifier's 0 V)
//   93    SIGTERM ends every component cleanly (status 128 + 15)
#include <gtest/gtest.h>
#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "hasel/dds/dds.hpp"
#include "hasel/deploy/process.hpp"
#include "hasel/service/runtime.hpp"
#include "lockstep_trace.hpp"
#include "rig_files.hpp"
#include "stream_reader.hpp"

namespace fs = std::filesystem;
using nlohmann::json;
using namespace hasel;

namespace {

const std::string kSrc = HASEL_SOURCE_DIR;
const char* kHasel = HASEL_CLI_EXE;
const std::map<std::string, std::string>& kExe = rig_test::service_executables();
const std::vector<std::string>& kFive = rig_test::kLoopServices;
using Child = deploy::ChildProcess;

json rig_config(const std::string& file) {
  const std::string dir = kSrc + "/deploy/services/";
  json j = json::parse(deploy::read_file(dir + file));
  j["scenario"] = fs::absolute(dir + j["scenario"].get<std::string>()).lexically_normal().string();
  j["controller_file"] =
      fs::absolute(dir + j["controller_file"].get<std::string>()).lexically_normal().string();
  j["plant_simulator"]["wait_for"] = json::array({"test_driver"});
  return j;
}

std::string join(const std::vector<std::string>& v) {
  std::string s;
  for (const auto& x : v) s += (s.empty() ? "" : ",") + x;
  return s;
}

/// The driver's view of a lockstep run: truth, reference, command, measurement and DAC.
class Bus {
 public:
  Bus(int domain, const std::string& tag) {
    dds::LoopbackOptions net;
    net.tag = tag;
    pp_ = std::make_unique<dds::DomainParticipant>(dds::make_loopback_participant(domain, net));
    hb_ = std::make_unique<service::HeartbeatPublisher>(*pp_, "test_driver");
    truth_.open(*pp_, service::Mode::kLockstep, "sim");
    ref_.open(*pp_, service::Mode::kLockstep, "sim");
    cmd_.open(*pp_, service::Mode::kLockstep, "sim");
    meas_.open(*pp_, service::Mode::kLockstep, "sim");
    dac_.open(*pp_, service::Mode::kLockstep, "sim");
  }
  void join(double timeout_s = 30) {
    const auto t = std::chrono::milliseconds(static_cast<int64_t>(timeout_s * 1000));
    const std::pair<bool, const char*> writers[] = {
        {truth_.reader->wait_for_writers(1, t), "SimTruth"},
        {ref_.reader->wait_for_writers(1, t), "Reference"},
        {cmd_.reader->wait_for_writers(1, t), "VoltageCommand"},
        {meas_.reader->wait_for_writers(1, t), "Measurement"},
        {dac_.reader->wait_for_writers(1, t), "DacCommand"}};
    for (const auto& [found, topic] : writers) ASSERT_TRUE(found) << "no " << topic << " writer";
    hb_->set_state(hasel_SERVICE_RUNNING);
  }
  void drain() {
    truth_.take_into(truth);
    ref_.take_into(ref);
    cmd_.take_into(cmd);
    meas_.take_into(meas);
    dac_.take_into(dac);
  }
  std::vector<msg::SimTruth> truth;
  std::vector<msg::Reference> ref;
  std::vector<msg::VoltageCommand> cmd;
  std::vector<msg::Measurement> meas;
  std::vector<msg::DacCommand> dac;

 private:
  std::unique_ptr<dds::DomainParticipant> pp_;
  std::unique_ptr<service::HeartbeatPublisher> hb_;
  rig_test::StreamReader<msg::SimTruth> truth_;
  rig_test::StreamReader<msg::Reference> ref_;
  rig_test::StreamReader<msg::VoltageCommand> cmd_;
  rig_test::StreamReader<msg::Measurement> meas_;
  rig_test::StreamReader<msg::DacCommand> dac_;
};

/// A rig run: `composed` services in one `hasel container` process, the rest as processes of
/// their own; `extra` is appended to the container's command line.
class RigRun {
 public:
  RigRun(const std::string& name, int domain, const json& cfg,
         const std::vector<std::string>& composed, const std::vector<std::string>& extra = {})
      : tag_(name + "-" + std::to_string(getpid())),
        dir_((fs::temp_directory_path() / ("hasel_ct_" + tag_)).string()),
        bus(domain, tag_) {
    fs::create_directories(dir_);
    cfg_ = dir_ + "/rig.json";
    std::ofstream(cfg_) << cfg.dump(2);
    const std::vector<std::string> common = {"--config", cfg_, "--domain", std::to_string(domain),
                                             "--tag",    tag_};
    for (const auto& s : kFive) {
      if (std::find(composed.begin(), composed.end(), s) != composed.end()) continue;
      procs_[s] = std::make_unique<Child>(kExe.at(s), common, log(s));
    }
    if (!composed.empty()) {
      std::vector<std::string> args = {"container", "--services", join(composed)};
      args.insert(args.end(), common.begin(), common.end());
      args.insert(args.end(), extra.begin(), extra.end());
      procs_["container"] = std::make_unique<Child>(kHasel, args, log("container"));
    }
  }
  ~RigRun() {
    procs_.clear();
    std::error_code ec;
    if (!::testing::Test::HasFailure()) fs::remove_all(dir_, ec);
  }
  std::string log(const std::string& who) const { return dir_ + "/" + who + ".log"; }
  std::string slurp(const std::string& who) const { return deploy::read_file(log(who)); }
  const std::string& dir() const { return dir_; }
  Child& proc(const std::string& who) { return *procs_.at(who); }

  /// Records until `who` exits (its status) or the timeout (nullopt); `each` after every drain.
  std::optional<int> record_until_exit(const std::string& who, double timeout_s,
                                       const std::function<void()>& each = nullptr) {
    const int64_t end = service::monotonic_ns() + static_cast<int64_t>(timeout_s * 1e9);
    std::optional<int> st;
    while (service::monotonic_ns() < end) {
      bus.drain();
      if (each) each();
      st = proc(who).wait(0.005);
      if (st) break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    bus.drain();
    return st;
  }

 private:
  std::string tag_, dir_, cfg_;

 public:
  Bus bus;

 private:
  std::map<std::string, std::unique_ptr<Child>> procs_;
};

template <typename T>
void by_time(std::vector<T>& v) {
  std::stable_sort(v.begin(), v.end(),
                   [](const T& a, const T& b) { return a.sample_time_ns < b.sample_time_ns; });
}

}  // namespace

// The lockstep Fig. 8 loop gives the same bits as five processes and as one container: the
// components keep their nodes, topics, QoS and partitions; only the transport differs.
TEST(Container, LockstepFig8BitIdenticalToMultiProcess) {
  const double D = 1.0;  // the approach and the start of the 0.5 mm plateau
  json cfg = rig_config("rig_lockstep.json");
  cfg["plant_simulator"]["duration_s"] = D;
  std::vector<rig_test::Trace> traces;
  std::vector<std::vector<msg::Measurement>> meas;
  std::vector<std::vector<msg::DacCommand>> dac;
  for (int composed = 0; composed < 2; ++composed) {
    SCOPED_TRACE(composed ? "container" : "multi-process");
    RigRun run(composed ? "ct-fig8" : "mp-fig8", 90 + composed, cfg,
               composed ? kFive : std::vector<std::string>{});
    run.bus.join();
    const std::string who = composed ? "container" : "plant_simulator";
    const auto st = run.record_until_exit(who, 120);
    ASSERT_TRUE(st.has_value()) << who << " did not finish";
    ASSERT_EQ(*st, 0) << run.slurp(who);
    if (composed) {
      const std::string log = run.slurp("container");
      EXPECT_NE(log.find("container: 5 component(s)"), std::string::npos) << log;
      for (const auto& s : kFive)
        EXPECT_NE(log.find(s + "-0 summary {"), std::string::npos) << s << "\n" << log;
    }
    traces.push_back(rig_test::lockstep_trace(run.bus.truth, run.bus.ref, run.bus.cmd));
    by_time(run.bus.meas);
    by_time(run.bus.dac);
    meas.push_back(run.bus.meas);
    dac.push_back(run.bus.dac);
  }
  const size_t n = static_cast<size_t>(std::llround(D / 1e-3)) + 1;
  ASSERT_EQ(traces[0].t.size(), n);
  ASSERT_EQ(traces[1].t.size(), n);
  ASSERT_EQ(meas[0].size(), n);
  ASSERT_EQ(meas[1].size(), n);
  ASSERT_EQ(dac[0].size(), n);
  ASSERT_EQ(dac[1].size(), n);
  for (size_t i = 0; i < n; ++i) {
    ASSERT_EQ(traces[0].t[i], traces[1].t[i]) << "tick " << i;
    ASSERT_EQ(traces[0].q[i], traces[1].q[i]) << "tick " << i;
    ASSERT_EQ(traces[0].qr[i], traces[1].qr[i]) << "tick " << i;
    ASSERT_EQ(traces[0].v[i], traces[1].v[i]) << "tick " << i;
    ASSERT_EQ(meas[0][i].q_m, meas[1][i].q_m) << "tick " << i;
    ASSERT_EQ(dac[0][i].dac_V, dac[1][i].dac_V) << "tick " << i;
  }
  // Not a run that stayed at rest: the loop moved the actuator towards the plateau.
  EXPECT_GT(*std::max_element(traces[1].q.begin(), traces[1].q.end()), 0.25e-3);
}

// The controller fails mid-run (its sensor, a process of its own, stalls: no Measurement for
// the controller's peer_timeout_s of 1 s, the others keep the file's 15 s): the container stops the
// other components, which end through their exit paths (the amplifier's 0 V), and exits with the
// controller's status, naming it.
TEST(Container, FailedComponentStopsTheContainerNamingIt) {
  json cfg = rig_config("rig_lockstep.json");
  cfg["plant_simulator"]["duration_s"] = 30.0;
  json ctl = cfg;
  ctl["peer_timeout_s"] = 1.0;
  const std::string dir =
      (fs::temp_directory_path() / ("hasel_ct_ctl_" + std::to_string(getpid()))).string();
  fs::create_directories(dir);
  const std::string ctl_path = dir + "/controller.json";
  std::ofstream(ctl_path) << ctl.dump(2);
  RigRun run("ct-fail", 92, cfg,
             {"reference_generator", "controller", "amplifier_output", "plant_simulator"},
             {"--for", "controller", "--config", ctl_path});
  run.bus.join();
  bool stalled = false;
  int64_t stalled_at = 0;
  const auto st = run.record_until_exit("container", 60, [&] {
    if (!stalled && run.bus.truth.size() > 200) {
      stalled = true;
      stalled_at = service::monotonic_ns();
      run.proc("sensor_acquisition").signal(SIGSTOP);
    }
  });
  run.proc("sensor_acquisition").signal(SIGCONT);
  ASSERT_TRUE(stalled) << run.slurp("container");
  ASSERT_TRUE(st.has_value()) << "the container did not end\n" << run.slurp("container");
  const double s = static_cast<double>(service::monotonic_ns() - stalled_at) * 1e-9;
  const std::string log = run.slurp("container");
  std::cout << "  container ended " << s << " s after the stall, status " << *st << "\n";
  EXPECT_EQ(*st, 3) << log;  // a peer timeout
  EXPECT_NE(log.find("controller: peer timeout"), std::string::npos) << log;
  EXPECT_NE(log.find("container: component controller failed (status 3): stopping the others"),
            std::string::npos)
      << log;
  EXPECT_NE(log.find("container: failed: component controller (status 3)"), std::string::npos)
      << log;
  // The others were stopped by the container, before their own 5 s timeouts.
  EXPECT_NE(log.find("amplifier_output-0: exit (stop requested)"), std::string::npos) << log;
  EXPECT_NE(log.find("amplifier_output-0 summary {"), std::string::npos) << log;
  EXPECT_NE(log.find("reference_generator-0: exit (stop requested)"), std::string::npos) << log;
  EXPECT_EQ(log.find("amplifier_output: peer timeout"), std::string::npos) << log;
  // Before any other component's own timeout (the file's peer_timeout_s = 15 s) could end it.
  EXPECT_LT(s, cfg["peer_timeout_s"].get<double>());
  std::error_code ec;
  if (!::testing::Test::HasFailure()) fs::remove_all(dir, ec);
}

// SIGTERM to the container: every component ends as its process would on SIGTERM (the
// summary printed, the amplifier through its 0 V exit path) and the container exits 128 + 15.
TEST(Container, SigtermEndsEveryComponentCleanly) {
  json cfg = rig_config("rig_lockstep.json");
  cfg["plant_simulator"]["duration_s"] = 30.0;
  RigRun run("ct-term", 93, cfg, kFive);
  run.bus.join();
  bool sent = false;
  const auto st = run.record_until_exit("container", 60, [&] {
    if (!sent && run.bus.truth.size() > 200) {
      sent = true;
      run.proc("container").signal(SIGTERM);
    }
  });
  ASSERT_TRUE(sent);
  ASSERT_TRUE(st.has_value()) << "the container did not end\n" << run.slurp("container");
  const std::string log = run.slurp("container");
  EXPECT_EQ(*st, 128 + SIGTERM) << log;
  for (const auto& s : kFive) {
    SCOPED_TRACE(s);
    EXPECT_NE(log.find(s + "-0 summary {"), std::string::npos) << log;
    EXPECT_NE(log.find("container: " + s + " ended"), std::string::npos) << log;
  }
  for (const auto& s :
       {"reference_generator", "sensor_acquisition", "controller", "amplifier_output"})
    EXPECT_NE(log.find(std::string(s) + "-0: exit (signal 15)"), std::string::npos) << log;
  EXPECT_NE(log.find("plant_simulator-0: exit (signal)"), std::string::npos) << log;
  EXPECT_EQ(log.find("failed"), std::string::npos) << log;
  // The run stopped mid-way: far fewer ticks than the 30 s scenario.
  EXPECT_LT(run.bus.truth.size(), 30000u);
}

// DDS Security cannot compose: given an identity's folder (as `hasel launch` gives a secured
// service) or the whole material, a container of more than one kind refuses to start, status
// 2, naming the variable; no participant is created (no domain id).
TEST(Container, SecuredContainerOfSeveralKindsIsRefused) {
  const std::string dir =
      (fs::temp_directory_path() / ("hasel_ct_sec_" + std::to_string(getpid()))).string();
  fs::create_directories(dir);
  for (const char* var : {"HASEL_SECURITY_IDENTITY_DIR", "HASEL_SECURITY_DIR"}) {
    SCOPED_TRACE(var);
    deploy::ProcessSpec spec;
    spec.name = "container";
    spec.exe = kHasel;
    spec.args = {"container", "--services", "controller,amplifier_output", "--config",
                 (fs::path(kSrc) / "deploy/services/rig_lockstep.json").string()};
    spec.env[var] = dir + "/controller";
    spec.log_file = dir + "/" + var + ".log";
    Child c(spec);
    const auto st = c.wait(30);
    ASSERT_TRUE(st.has_value());
    const std::string log = deploy::read_file(spec.log_file);
    EXPECT_EQ(*st, 2) << log;
    EXPECT_NE(log.find(std::string(var) + " is set: DDS Security"), std::string::npos) << log;
    EXPECT_EQ(log.find("component(s)"), std::string::npos) << log;
  }
  fs::remove_all(dir);
}
