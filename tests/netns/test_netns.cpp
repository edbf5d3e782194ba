// Across machines (issue 5 §4) on one machine: two network namespaces made by this test, joined
// by a veth pair with addresses of its own (10.231.0.1/24 controller side, 10.231.0.2/24 plant
// side). reference_generator, sensor_acquisition and controller run in the controller
// namespace; amplifier_output, plant_simulator and the recorder in the plant namespace. Every
// process reads a per-namespace Cyclone XML through CYCLONEDDS_URI (the veth interface, no
// multicast, unicast peers = both addresses) and gets its Discovery/Tag from --tag. Real time,
// rig_realtime.json with a short duration. The loop crosses the link twice per period
// (AdcFrame plant -> sensor, VoltageCommand controller -> amplifier).
//
// The test runs the loop, takes the controller's end of the link down, and reads the recording
// made inside the plant namespace (common/recording): the amplifier's watchdog drives the DAC to
// 0 V. Needs root and iproute2; skips with a message where namespaces cannot be made.
//
// AcrossThreeHosts (issue 19 section 4): three namespaces on a bridge, two of them running a
// composed process (hasel container) for their own actuators, the third the recorder and the
// dashboard (see the fixture).
#include <fcntl.h>
#include <gtest/gtest.h>
#include <net/if.h>
#include <sched.h>
#include <signal.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <limits>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <set>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "hasel/dds/dds.hpp"
#include "hasel/deploy/deployment.hpp"
#include "hasel/deploy/process.hpp"
#include "hasel/recording/reader.hpp"

namespace fs = std::filesystem;
using nlohmann::json;
using namespace hasel;

namespace {

const std::string kSrc = HASEL_SOURCE_DIR;
constexpr int kDomain = 180;
constexpr int kThreeHostsDomain = 95;
const std::string kNsPrefix = "hasel-netns-";  // + <pid>-ctl / <pid>-plant
const std::string kCtlAddr = "10.231.0.1";
const std::string kPlantAddr = "10.231.0.2";

int64_t realtime_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}
int64_t monotonic_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

std::string slurp(const std::string& path) { return deploy::read_file(path); }

json summary_of(const std::string& log) { return deploy::summary_in_log(log); }

struct Cmd {
  int status;
  std::string output;  // stdout + stderr
};

// A shell command (only names and addresses made by this test go into it).
Cmd run(const std::string& cmd) {
  Cmd r{-1, {}};
  FILE* p = popen((cmd + " 2>&1").c_str(), "r");
  if (!p) return r;
  char buf[512];
  while (fgets(buf, sizeof buf, p)) r.output += buf;
  const int st = pclose(p);
  r.status = WIFEXITED(st) ? WEXITSTATUS(st) : 128 + (WIFSIGNALED(st) ? WTERMSIG(st) : 0);
  return r;
}

void must(const std::string& cmd) {
  const Cmd r = run(cmd);
  if (r.status != 0)
    throw std::runtime_error("`" + cmd + "` failed (" + std::to_string(r.status) +
                             "): " + r.output);
}

// Namespaces left behind by a run of this test that was killed (its pid no longer exists).
void remove_stale_namespaces() {
  std::istringstream list(run("ip netns list").output);
  for (std::string line; std::getline(list, line);) {
    const std::string name = line.substr(0, line.find(' '));
    if (name.rfind(kNsPrefix, 0) != 0) continue;
    const pid_t pid = static_cast<pid_t>(std::atol(name.c_str() + kNsPrefix.size()));
    if (pid > 0 && ::kill(pid, 0) != 0 && errno == ESRCH) run("ip netns delete " + name);
  }
}

// Two network namespaces joined by a veth pair; deleted (with the pair) on destruction.
class TwoHosts {
 public:
  // Throws std::runtime_error naming the failing command.
  TwoHosts() {
    const std::string id = std::to_string(getpid());
    ctl_ns_ = kNsPrefix + id + "-ctl";
    plant_ns_ = kNsPrefix + id + "-plant";
    ctl_if_ = "hn" + id + "c";  // <= 15 characters (IFNAMSIZ)
    plant_if_ = "hn" + id + "p";
    remove_stale_namespaces();
    run("ip netns delete " + ctl_ns_);  // same pid, an earlier case of this process
    run("ip netns delete " + plant_ns_);
    must("ip netns add " + ctl_ns_);
    made_ctl_ = true;
    must("ip netns add " + plant_ns_);
    made_plant_ = true;
    // Both ends are created inside their namespaces: nothing appears in the caller's network.
    must("ip link add " + ctl_if_ + " netns " + ctl_ns_ + " type veth peer name " + plant_if_ +
         " netns " + plant_ns_);
    must("ip -n " + ctl_ns_ + " addr add " + kCtlAddr + "/24 dev " + ctl_if_);
    must("ip -n " + plant_ns_ + " addr add " + kPlantAddr + "/24 dev " + plant_if_);
    for (const auto& [ns, dev] : {std::pair{ctl_ns_, ctl_if_}, std::pair{plant_ns_, plant_if_}}) {
      must("ip -n " + ns + " link set lo up");  // local delivery to the namespace's own address
      must("ip -n " + ns + " link set " + dev + " up");
    }
  }
  ~TwoHosts() {
    if (ctl_sock_ >= 0) close(ctl_sock_);
    if (made_ctl_) run("ip netns delete " + ctl_ns_);
    if (made_plant_) run("ip netns delete " + plant_ns_);
  }
  TwoHosts(const TwoHosts&) = delete;
  TwoHosts& operator=(const TwoHosts&) = delete;

  // Takes the controller's end of the link down: clears IFF_UP as `ip link set <if> down`
  // does, with an ioctl on a socket of the controller namespace opened beforehand, so the
  // moment is known to microseconds (a fork + exec of `ip` takes ~70 ms on this loaded
  // machine). The plant namespace keeps its address and its local traffic between amplifier,
  // plant and recorder; its end only loses the carrier.
  void prepare_cut() {
    // setns() moves only the calling thread: a short-lived thread opens the socket there.
    std::string error;
    std::thread([&] {
      const int ns = open(("/run/netns/" + ctl_ns_).c_str(), O_RDONLY | O_CLOEXEC);
      if (ns < 0 || setns(ns, CLONE_NEWNET) != 0) {
        error = std::string("setns: ") + std::strerror(errno);
      } else {
        ctl_sock_ = socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
        if (ctl_sock_ < 0) error = std::string("socket: ") + std::strerror(errno);
      }
      if (ns >= 0) close(ns);
    }).join();
    if (!error.empty()) throw std::runtime_error("controller namespace " + ctl_ns_ + ": " + error);
  }
  void cut_link() {
    ifreq ifr{};
    std::snprintf(ifr.ifr_name, IFNAMSIZ, "%s", ctl_if_.c_str());
    if (ioctl(ctl_sock_, SIOCGIFFLAGS, &ifr) != 0)
      throw std::runtime_error("SIOCGIFFLAGS " + ctl_if_);
    ifr.ifr_flags = static_cast<short>(ifr.ifr_flags & ~IFF_UP);
    if (ioctl(ctl_sock_, SIOCSIFFLAGS, &ifr) != 0)
      throw std::runtime_error("SIOCSIFFLAGS " + ctl_if_);
  }
  /// `ip -n <ctl> link show <if>`, to check the cut.
  std::string ctl_link_state() const {
    return run("ip -n " + ctl_ns_ + " -o link show " + ctl_if_).output;
  }

  const std::string& ctl_ns() const { return ctl_ns_; }
  const std::string& plant_ns() const { return plant_ns_; }
  const std::string& ctl_if() const { return ctl_if_; }
  const std::string& plant_if() const { return plant_if_; }

 private:
  std::string ctl_ns_, plant_ns_, ctl_if_, plant_if_;
  bool made_ctl_ = false, made_plant_ = false;
  int ctl_sock_ = -1;
};

// Hosts on one switch: namespace <prefix><pid>-h<i> holds veth hn<pid>h<i> (10.232.0.<i+1>/24);
// the other end of each veth is a port of a bridge in a fourth namespace, <prefix><pid>-sw,
// which has no address (it is the switch). Deleted on destruction.
class SwitchedHosts {
 public:
  explicit SwitchedHosts(size_t n) {
    const std::string id = std::to_string(getpid());
    remove_stale_namespaces();
    switch_ns_ = kNsPrefix + id + "-sw";
    const std::string bridge = "hn" + id + "br";
    for (size_t i = 0; i < n; ++i) {
      ns_.push_back(kNsPrefix + id + "-h" + std::to_string(i));
      if_.push_back("hn" + id + "h" + std::to_string(i));  // <= 15 characters (IFNAMSIZ)
      addr_.push_back("10.232.0." + std::to_string(i + 1));
    }
    for (const std::string& ns : all()) run("ip netns delete " + ns);  // an earlier case
    for (const std::string& ns : all()) {
      must("ip netns add " + ns);
      made_.push_back(ns);
      must("ip -n " + ns + " link set lo up");
    }
    must("ip -n " + switch_ns_ + " link add " + bridge + " type bridge");
    for (size_t i = 0; i < n; ++i) {
      const std::string port = "hn" + id + "s" + std::to_string(i);
      must("ip link add " + if_[i] + " netns " + ns_[i] + " type veth peer name " + port +
           " netns " + switch_ns_);
      must("ip -n " + switch_ns_ + " link set " + port + " master " + bridge);
      must("ip -n " + switch_ns_ + " link set " + port + " up");
      must("ip -n " + ns_[i] + " addr add " + addr_[i] + "/24 dev " + if_[i]);
      must("ip -n " + ns_[i] + " link set " + if_[i] + " up");
    }
    must("ip -n " + switch_ns_ + " link set " + bridge + " up");
  }
  ~SwitchedHosts() {
    for (const std::string& ns : made_) run("ip netns delete " + ns);
  }
  SwitchedHosts(const SwitchedHosts&) = delete;
  SwitchedHosts& operator=(const SwitchedHosts&) = delete;

  const std::string& ns(size_t i) const { return ns_.at(i); }
  const std::string& interface(size_t i) const { return if_.at(i); }
  const std::vector<std::string>& addresses() const { return addr_; }

 private:
  std::vector<std::string> all() const {
    std::vector<std::string> v = ns_;
    v.push_back(switch_ns_);
    return v;
  }
  std::string switch_ns_;
  std::vector<std::string> ns_, if_, addr_, made_;
};

using Child = deploy::ChildProcess;

// `ip netns exec <ns> <exe> <args>` with CYCLONEDDS_URI; stdout and stderr to a log. SIGTERM
// then SIGKILL after 3 s on destruction (ip netns exec execs the program in place, so the pid is
// the service's).
std::unique_ptr<Child> start_in_namespace(const std::string& ns, const std::string& exe,
                                          const std::vector<std::string>& args,
                                          const std::string& cyclone_uri, const std::string& name,
                                          const std::string& log) {
  deploy::ProcessSpec spec;
  spec.name = name;
  spec.exe = deploy::find_executable("ip", "");
  if (spec.exe.empty()) spec.exe = "ip";  // fails to exec: status 127, the reason in the log
  spec.args = {"netns", "exec", ns, exe};
  spec.args.insert(spec.args.end(), args.begin(), args.end());
  spec.env["CYCLONEDDS_URI"] = cyclone_uri;
  spec.log_file = log;
  return std::make_unique<Child>(spec);
}

json rig_config(const std::string& file) {
  const std::string dir = kSrc + "/deploy/services/";
  json j = json::parse(slurp(dir + file));
  j["scenario"] = fs::absolute(dir + j["scenario"].get<std::string>()).lexically_normal().string();
  j["controller_file"] =
      fs::absolute(dir + j["controller_file"].get<std::string>()).lexically_normal().string();
  return j;
}

/// Cyclone XML of one namespace: its link, no multicast, unicast discovery to every host's
/// address (also between the processes of the same namespace). The tag comes from --tag.
std::string cyclone_xml(const std::string& interface, const std::vector<std::string>& peers) {
  deploy::NetworkSpec n;
  n.interface = interface;
  n.allow_multicast = false;
  n.peers = peers;
  n.max_participant_index = 64;
  n.dont_route = false;
  return deploy::cyclone_xml(n, "");
}

double percentile(std::vector<double> v, double p) {
  if (v.empty()) return 0;
  const auto k = static_cast<size_t>(p * static_cast<double>(v.size() - 1));
  std::nth_element(v.begin(), v.begin() + static_cast<std::ptrdiff_t>(k), v.end());
  return v[k];
}

// Tracking from a recording's Measurement (sample_time_ns, q_m) and Reference (sample_time_ns,
// q_ref_m) columns: every measurement from 0.5 s of reference time (past the first approach) to
// `until_ns` against the latest reference. The median relative error is robust to the
// transients a loaded machine causes (lost best-effort frames, an unlatched watchdog trip, a late
// plant tick; no tracking at all gives ~1); the mean on the 0.5 mm plateau ([1.0, 1.5) s, as
// Rig.RealtimeTracksAndReportsDeadlines) is a figure.
struct Tracking {
  size_t samples = 0;
  double median_er = NAN;
  int plateau_samples = 0;
  double plateau_mean_er = NAN;
};
Tracking tracking(const std::vector<std::vector<double>>& meas,
                  const std::vector<std::vector<double>>& ref, double until_ns) {
  Tracking t;
  if (ref[0].empty()) return t;
  const double r0 = ref[0].front();
  std::vector<double> rel;
  double plateau_err = 0;
  size_t j = 0;
  for (size_t i = 0; i < meas[0].size() && meas[0][i] < until_ns; ++i) {
    while (j + 1 < ref[0].size() && ref[0][j + 1] <= meas[0][i]) ++j;
    const double tr = (meas[0][i] - r0) * 1e-9;
    const double e = std::fabs(meas[1][i] - ref[1][j]);
    if (tr >= 0.5) rel.push_back(e / std::max(ref[1][j], 0.5e-3));
    if (tr >= 1.0 && tr < 1.5) {
      plateau_err += e;
      ++t.plateau_samples;
    }
  }
  t.samples = rel.size();
  if (!rel.empty()) t.median_er = percentile(rel, 0.5);
  if (t.plateau_samples > 0) t.plateau_mean_er = plateau_err / t.plateau_samples / 0.5e-3;
  return t;
}

// The common part of the fixtures: a temporary folder, the tag, the children (stopped before
// the namespaces go). SetUp skips where namespaces cannot be made.
class NamespacedRun : public ::testing::Test {
 protected:
  void SetUp() override {
    // Skips first: where namespaces are not permitted the test says why and does nothing.
    if (geteuid() != 0)
      GTEST_SKIP() << "network namespaces need root (ip netns add); euid " << geteuid();
    if (run("ip -V").status != 0) GTEST_SKIP() << "iproute2 (`ip`) not available";
    try {
      make_hosts();
    } catch (const std::exception& e) {
      GTEST_SKIP() << "network namespaces not permitted here: " << e.what();
    }
    tag_ = "netns-" + std::to_string(getpid());
    dir_ = (fs::temp_directory_path() / ("hasel_netns_" + std::to_string(getpid()))).string();
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override {
    children_.clear();  // before the namespaces go
    remove_hosts();
    std::error_code ec;
    if (!dir_.empty() && !HasFailure()) fs::remove_all(dir_, ec);
  }
  virtual void make_hosts() = 0;  // throws std::runtime_error naming the failing command
  virtual void remove_hosts() = 0;

  std::string log(const std::string& name) const { return dir_ + "/" + name + ".log"; }

  Child& start(const std::string& name, const std::string& ns, const std::string& exe,
               const std::vector<std::string>& args, const std::string& xml_file) {
    children_[name] = start_in_namespace(ns, exe, args, "file://" + xml_file, name, log(name));
    return *children_[name];
  }
  Child& child(const std::string& name) { return *children_.at(name); }

  std::string tag_, dir_;
  std::map<std::string, std::unique_ptr<Child>> children_;
};

class AcrossMachines : public NamespacedRun {
 protected:
  void make_hosts() override {
    hosts_ = std::make_unique<TwoHosts>();
    hosts_->prepare_cut();
  }
  void remove_hosts() override { hosts_.reset(); }

  std::unique_ptr<TwoHosts> hosts_;
};

// The loop runs across the link (tracking, DAC non-zero); the link goes down; the amplifier's
// watchdog drives the DAC to 0 V within its bound and AmplifierStatus says WATCHDOG.
TEST_F(AcrossMachines, LoopRunsAndLinkDownDrivesAmplifierToZero) {
  const double kDuration = 3.5;  // s of plant time
  const double kCutAfter = 2.0;  // s after the plant is RUNNING: past the 0.5 mm plateau
  json cfg = rig_config("rig_realtime.json");
  cfg["plant_simulator"]["duration_s"] = kDuration;
  cfg["plant_simulator"]["wait_for"] = json::array({"recorder"});  // recording from tick 0
  const std::string cfg_path = dir_ + "/rig.json";
  std::ofstream(cfg_path) << cfg.dump(2);
  const std::string ctl_xml = dir_ + "/cyclonedds-ctl.xml",
                    plant_xml = dir_ + "/cyclonedds-plant.xml";
  std::ofstream(ctl_xml) << cyclone_xml(hosts_->ctl_if(), {kCtlAddr, kPlantAddr}) << "\n";
  std::ofstream(plant_xml) << cyclone_xml(hosts_->plant_if(), {kCtlAddr, kPlantAddr}) << "\n";
  const std::vector<std::string> std_args{"--config", cfg_path, "--domain", std::to_string(kDomain),
                                          "--tag",    tag_};
  const std::string db = dir_ + "/rig.db";

  // Plant side: the recorder, the amplifier and the plant; controller side: the three others.
  // The plant starts its clock once the four peers and the recorder say RUNNING in their
  // heartbeats, i.e. once discovery across the link is complete.
  start("recorder", hosts_->plant_ns(), HASEL_RECORDER_EXE,
        {"-o", db, "--domain", std::to_string(kDomain), "--tag", tag_, "--partition", "sim",
         "--status-ms", "0"},
        plant_xml);
  start("amplifier_output", hosts_->plant_ns(), HASEL_AMPLIFIER_OUTPUT_EXE, std_args, plant_xml);
  start("reference_generator", hosts_->ctl_ns(), HASEL_REFERENCE_GENERATOR_EXE, std_args, ctl_xml);
  start("sensor_acquisition", hosts_->ctl_ns(), HASEL_SENSOR_ACQUISITION_EXE, std_args, ctl_xml);
  start("controller", hosts_->ctl_ns(), HASEL_CONTROLLER_EXE, std_args, ctl_xml);
  Child& plant =
      start("plant_simulator", hosts_->plant_ns(), HASEL_PLANT_SIMULATOR_EXE, std_args, plant_xml);

  // The plant prints "<instance>: realtime run of N ticks" once every peer is RUNNING.
  const int64_t wait_end =
      monotonic_ns() + static_cast<int64_t>((cfg["startup_timeout_s"].get<double>() + 20) * 1e9);
  int64_t running_at = 0;
  while (running_at == 0 && monotonic_ns() < wait_end) {
    if (slurp(log("plant_simulator")).find("realtime run of") != std::string::npos) {
      running_at = monotonic_ns();
    } else if (auto st = plant.wait(0.02)) {
      FAIL() << "plant exited with " << *st << " before running:\n"
             << slurp(log("plant_simulator"));
    }
  }
  ASSERT_GT(running_at, 0) << "the plant never started (discovery across the link?):\n"
                           << slurp(log("plant_simulator"));
  std::this_thread::sleep_for(std::chrono::nanoseconds(
      std::max<int64_t>(0, running_at + static_cast<int64_t>(kCutAfter * 1e9) - monotonic_ns())));
  ASSERT_FALSE(plant.wait(0)) << "plant ended before the cut:\n" << slurp(log("plant_simulator"));
  const int64_t cut_at = realtime_ns();
  hosts_->cut_link();
  const std::string link_after = hosts_->ctl_link_state();
  EXPECT_EQ(link_after.find(",UP"), std::string::npos) << link_after;

  const auto st = plant.wait(kDuration + 30);
  ASSERT_TRUE(st.has_value()) << "plant did not finish";
  ASSERT_EQ(*st, 0) << slurp(log("plant_simulator"));
  child("amplifier_output").wait(5);  // ends with the plant (writes 0 V at exit)
  const int rec_st = child("recorder").stop(SIGINT, 15);
  ASSERT_EQ(rec_st, 0) << slurp(log("recorder"));

  const recording::RecordingReader r(db);
  using namespace dds::topic_names;
  const auto dac =
      r.columns(std::string(kDacCommand), {"sample_time_ns", "source_time_ns", "dac_V"}, 0, "sim");
  const auto ref = r.columns(std::string(kReference), {"sample_time_ns", "q_ref_m"}, 0);
  const auto meas = r.columns(std::string(kMeasurement), {"sample_time_ns", "q_m"}, 0);
  const auto cmd =
      r.columns(std::string(kVoltageCommand), {"sample_time_ns", "v_cmd_V", "rx_time_ns"}, 0);
  const auto ast = r.columns(std::string(kAmplifierStatus),
                             {"sample_time_ns", "state", "watchdog_trips", "output_V"}, 0);
  const auto cst =
      r.columns(std::string(kControllerStatus),
                {"sample_time_ns", "latency_p50_ns", "latency_p99_ns", "latency_max_ns"}, 0);
  ASSERT_GT(ref[0].size(), 1000u) << "Reference did not cross the link";
  ASSERT_GT(meas[0].size(), 1000u) << "Measurement did not cross the link";
  ASSERT_GT(cmd[0].size(), 1000u) << "VoltageCommand did not cross the link";
  ASSERT_GT(dac[0].size(), 1000u);
  const auto t_cut = static_cast<double>(cut_at);

  // (1) The loop ran across the link: the DAC was driven, and the loop latency (ADC frame ->
  // DAC output) as a figure.
  size_t driven = 0;
  double dac_before = 0, loop_max_ms = 0;
  std::vector<double> loop_ms;  // ADC frame -> DAC output, first DAC sample of each frame
  double last_src = -1;
  for (size_t i = 0; i < dac[0].size() && dac[0][i] < t_cut; ++i) {
    driven += dac[2][i] > 0.05;
    dac_before = dac[2][i];
    if (dac[1][i] != last_src) {
      last_src = dac[1][i];
      loop_ms.push_back((dac[0][i] - dac[1][i]) * 1e-6);
      loop_max_ms = std::max(loop_max_ms, loop_ms.back());
    }
  }
  EXPECT_GT(driven, 1000u) << "DAC commands before the cut should be non-zero";
  ASSERT_GT(dac_before, 0.05) << "amplifier not driving at the cut";
  // Tracking up to the cut (tracking() says how).
  const Tracking tr = tracking(meas, ref, t_cut);
  ASSERT_GT(tr.samples, 500u) << "too few measurements between 0.5 s and the cut";
  const double median_er = tr.median_er, mean_er = tr.plateau_mean_er;
  const int n = tr.plateau_samples;
  EXPECT_LT(median_er, 0.1) << "measured position does not follow the reference";

  // (2) The cut: no command crosses any more; the DAC reaches 0 V and stays there. A loaded
  // machine can also trip the (unlatched) watchdog before the cut for a few periods, so the
  // figures are the start of the final run of 0 V samples and the last entry into WATCHDOG.
  // A command carries the sample time of the ADC frame it answers (stamped in the plant
  // namespace), so one sampled after the cut has crossed the link twice after it went down.
  // The recorder's receive time is no test: on a loaded machine it takes samples that arrived
  // before the cut tens of ms late (rx up to the plant's own lateness, see the figures).
  size_t cmds_after = 0, taken_late = 0;
  double last_rx_ms = -1;
  for (size_t i = 0; i < cmd[0].size(); ++i) {
    cmds_after += cmd[0][i] > t_cut;
    if (cmd[2][i] > t_cut) {
      ++taken_late;
      last_rx_ms = (cmd[2][i] - t_cut) * 1e-6;
    }
  }
  EXPECT_EQ(cmds_after, 0u) << "commands answering ADC frames sampled after the cut arrived";
  size_t first_zero = dac[0].size();
  while (first_zero > 0 && dac[2][first_zero - 1] == 0.0) --first_zero;
  ASSERT_LT(first_zero, dac[0].size()) << "the DAC did not end at 0 V";
  const double zero_at = dac[0][first_zero];
  size_t after = 0;
  for (size_t i = first_zero; i < dac[0].size(); ++i) after += dac[0][i] > t_cut;
  EXPECT_GT(zero_at, t_cut) << "the DAC was already at 0 V at the cut (not driving?)";
  EXPECT_GT(after, 500u) << "the run should go on for > 0.5 s at 0 V after the cut";
  double watchdog_at = 0, trips_before = 0, trips_end = 0;
  double prev_state = -1;
  for (size_t i = 0; i < ast[0].size(); ++i) {
    if (ast[1][i] == hasel_AMPLIFIER_WATCHDOG && prev_state != hasel_AMPLIFIER_WATCHDOG)
      watchdog_at = ast[0][i];
    if (ast[0][i] < t_cut) trips_before = ast[2][i];
    trips_end = std::max(trips_end, ast[2][i]);
    prev_state = ast[1][i];
  }
  ASSERT_GT(watchdog_at, t_cut) << "AmplifierStatus never entered WATCHDOG after the cut";
  EXPECT_GT(trips_end, trips_before) << "watchdog_trips did not count the cut";

  // Bound: the watchdog trips when no command was accepted for watchdog_periods periods (the
  // last one arrived at most one period before the cut, which only shortens this); the
  // amplifier evaluates it once per period (+1); the ramp from the output at the cut takes
  // output / ramp_down_V_per_s and reaches 0 on a period tick (+1). Plus 10 ms of scheduling
  // slack: seven processes of one rig on this loaded 2-core machine (the loop's own max is
  // several periods, see the figures).
  const auto& amp = cfg["amplifier_output"];
  const double period_ms = cfg["period_s"].get<double>() * 1e3;
  const double ramp_ms =
      dac_before * amp["gain_V_per_V"].get<double>() / amp["ramp_down_V_per_s"].get<double>() * 1e3;
  const double nominal_ms = (amp["watchdog_periods"].get<double>() + 2) * period_ms + ramp_ms;
  const double bound_ms = nominal_ms + 10.0;
  const double zero_ms = (zero_at - t_cut) * 1e-6;
  const double watchdog_ms = (watchdog_at - t_cut) * 1e-6;
  std::cout << "  across the link: " << loop_ms.size() << " frames before the cut, ADC -> DAC p50 "
            << percentile(loop_ms, 0.5) << " ms, p99 " << percentile(loop_ms, 0.99) << " ms, max "
            << loop_max_ms << " ms\n";
  if (!cst[0].empty()) {
    size_t k = 0;
    while (k + 1 < cst[0].size() && cst[0][k + 1] < t_cut) ++k;
    std::cout << "  controller (ADC frame -> VoltageCommand): p50 " << cst[1][k] * 1e-3
              << " us, p99 " << cst[2][k] * 1e-3 << " us, max " << cst[3][k] * 1e-3 << " us\n";
  }
  const json ps = summary_of(log("plant_simulator"));
  if (ps.is_object() && ps.contains("schedule_lateness")) {
    std::cout << "  plant schedule: lateness p99 " << ps["schedule_lateness"].value("p99_us", 0.0)
              << " us, max " << ps["schedule_lateness"].value("max_us", 0.0)
              << " us, deadline misses " << ps["schedule_lateness"].value("deadline_misses", 0)
              << " of " << ps.value("ticks", 0) << " ticks\n";
  }
  std::cout << "  measured q vs reference from 0.5 s to the cut: median e_r " << median_er << " ("
            << tr.samples << " samples); mean e_r on the 0.5 mm plateau " << mean_er << " (" << n
            << "); " << trips_before << " watchdog trips before the cut\n"
            << "  link down -> WATCHDOG after " << watchdog_ms << " ms, DAC 0 V after " << zero_ms
            << " ms (from " << dac_before * 1e3 << " V); bound " << bound_ms << " ms (nominal "
            << nominal_ms << ")\n"
            << "  commands taken by the recorder after the cut (all sampled before it): "
            << taken_late << ", the last " << last_rx_ms << " ms after\n";
  EXPECT_LT(zero_ms, bound_ms);
}

// Issue 19 section 4: actuators spread over two hosts, each running the five loop services
// composed into one process (`hasel container`), the recorder and the dashboard on a third host.
// Three namespaces on one switch (SwitchedHosts); every Cyclone XML names its host's veth and
// all three addresses as unicast peers. Real time, rig_realtime.json: host 0 serves actuators
// 0..1, host 1 actuators 2..3 (`actuators` in each host's copy of the file); both plants wait
// for the recorder's heartbeat, so the recording starts at tick 0 on each.
class AcrossThreeHosts : public NamespacedRun {
 protected:
  void make_hosts() override { hosts_ = std::make_unique<SwitchedHosts>(3); }
  void remove_hosts() override { hosts_.reset(); }

  std::unique_ptr<SwitchedHosts> hosts_;
};

TEST_F(AcrossThreeHosts, ComposedActuatorHostsRecordedAndWatchedFromAThird) {
  const double kDuration = 3.0;  // s of plant time
  const std::vector<std::vector<uint32_t>> kServes{{0, 1}, {2, 3}};
  const std::string kDomainArg = std::to_string(kThreeHostsDomain);
  const std::string kDashboardPort = "8642";  // the third host's own port space
  json base = rig_config("rig_realtime.json");
  base.erase("actuator_id");
  base["plant_simulator"]["duration_s"] = kDuration;
  base["plant_simulator"]["wait_for"] = json::array({"recorder"});
  std::vector<std::string> xml;
  for (size_t h = 0; h < 3; ++h) {
    xml.push_back(dir_ + "/cyclonedds-h" + std::to_string(h) + ".xml");
    std::ofstream(xml[h]) << cyclone_xml(hosts_->interface(h), hosts_->addresses()) << "\n";
  }
  const std::string db = dir_ + "/rig.db";
  const std::string recorder_host = hosts_->ns(2);

  // Host 2: the recorder and the dashboard (read-only: it writes nothing).
  start("recorder", recorder_host, HASEL_RECORDER_EXE,
        {"-o", db, "--domain", kDomainArg, "--tag", tag_, "--partition", "sim", "--status-ms", "0"},
        xml[2]);
  start("dashboard", recorder_host, HASEL_CLI_EXE,
        {"dashboard", "--domain", kDomainArg, "--tag", tag_, "--port", kDashboardPort,
         "--recording", db},
        xml[2]);
  // Hosts 0 and 1: one container each, serving their actuators.
  std::vector<std::string> host_logs;
  for (size_t h = 0; h < 2; ++h) {
    json cfg = base;
    cfg["actuators"] = kServes[h];
    const std::string path = dir_ + "/rig-h" + std::to_string(h) + ".json";
    std::ofstream(path) << cfg.dump(2);
    const std::string name = "host" + std::to_string(h);
    start(name, hosts_->ns(h), HASEL_CLI_EXE,
          {"container", "--services",
           "reference_generator,sensor_acquisition,controller,amplifier_output,plant_simulator",
           "--config", path, "--domain", kDomainArg, "--tag", tag_},
          xml[h]);
    host_logs.push_back(name);
  }

  // Each plant prints "<instance>: realtime run of N ticks" once its peers and the recorder
  // say RUNNING, i.e. once discovery across the switch is complete.
  const int64_t wait_end =
      monotonic_ns() + static_cast<int64_t>((base["startup_timeout_s"].get<double>() + 20) * 1e9);
  std::vector<bool> running(2, false);
  while (!(running[0] && running[1]) && monotonic_ns() < wait_end) {
    for (size_t h = 0; h < 2; ++h) {
      if (running[h]) continue;
      running[h] = slurp(log(host_logs[h])).find("realtime run of") != std::string::npos;
      if (auto st = child(host_logs[h]).wait(0.01))
        FAIL() << host_logs[h] << " exited with " << *st << " before running:\n"
               << slurp(log(host_logs[h]));
    }
  }
  for (size_t h = 0; h < 2; ++h)
    ASSERT_TRUE(running[h]) << host_logs[h] << " never started (discovery across the switch?):\n"
                            << slurp(log(host_logs[h]));

  // Mid-run, the dashboard on the third host shows every actuator of both hosts and both
  // hosts' services (its /api/state, read inside that namespace).
  std::this_thread::sleep_for(std::chrono::milliseconds(1500));
  const Cmd state = run("ip netns exec " + recorder_host +
                        " curl -sS --max-time 5 http://127.0.0.1:" + kDashboardPort + "/api/state");
  ASSERT_EQ(state.status, 0) << "dashboard /api/state: " << state.output << "\n"
                             << slurp(log("dashboard"));
  const json live = json::parse(state.output);
  std::set<std::string> services;
  for (const auto& sv : live.at("services")) services.insert(sv.at("service").get<std::string>());
  for (const char* k : {"plant_simulator", "controller", "amplifier_output"})
    for (const char* range : {"-0..1", "-2..3"})
      EXPECT_TRUE(services.count(std::string(k) + range))
          << "the dashboard does not see " << k << range << "; it sees " << json(services).dump();
  for (const auto& ids : kServes) {
    for (uint32_t a : ids) {
      const std::string key = std::to_string(a);
      ASSERT_TRUE(live.at("actuators").contains(key))
          << "the dashboard has no actuator " << a << ": " << live.at("actuators").dump();
      EXPECT_GT(live["actuators"][key]["points"].size(), 50u)
          << "actuator " << a << ": too few points on the dashboard after 1.5 s";
    }
  }

  for (size_t h = 0; h < 2; ++h) {
    const auto st = child(host_logs[h]).wait(kDuration + 30);
    ASSERT_TRUE(st.has_value()) << host_logs[h] << " did not finish";
    EXPECT_EQ(*st, 0) << slurp(log(host_logs[h]));
  }
  EXPECT_EQ(child("dashboard").stop(SIGINT, 10), 0) << slurp(log("dashboard"));
  const int rec_st = child("recorder").stop(SIGINT, 15);
  ASSERT_EQ(rec_st, 0) << slurp(log("recorder"));

  // The recording made on the third host holds every actuator's loop, which crossed the switch
  // to reach it: per actuator the AdcFrames of the whole run, its commands, and its tracking.
  const recording::RecordingReader r(db);
  using namespace dds::topic_names;
  const double ticks = kDuration / base["period_s"].get<double>();
  for (size_t h = 0; h < 2; ++h) {
    const json ps = deploy::summary_in_log(log(host_logs[h]), "plant_simulator");
    const json& lat = ps.contains("schedule_lateness") ? ps["schedule_lateness"] : json::object();
    std::cout << "  " << host_logs[h] << " (actuators " << json(kServes[h]).dump()
              << "): plant deadline misses " << lat.value("deadline_misses", 0) << " of "
              << ps.value("ticks", 0) << " ticks, lateness p99 " << lat.value("p99_us", 0.0)
              << " us, max " << lat.value("max_us", 0.0) << " us\n";
    for (uint32_t a : kServes[h]) {
      const int64_t adc = r.count(std::string(kAdcFrame), a, "sim");
      const int64_t dac = r.count(std::string(kDacCommand), a, "sim");
      const int64_t cmd = r.count(std::string(kVoltageCommand), a);
      EXPECT_GT(static_cast<double>(adc), 0.95 * ticks) << "actuator " << a << " AdcFrames";
      // A controller behind on a loaded host answers the newest frame and skips the older ones
      // (2529 of 3001 with two busy loops beside the test); the amplifier writes every period.
      EXPECT_GT(static_cast<double>(cmd), 0.5 * ticks) << "actuator " << a << " VoltageCommands";
      EXPECT_GT(static_cast<double>(dac), 0.9 * ticks) << "actuator " << a << " DacCommands";
      const auto ref = r.columns(std::string(kReference), {"sample_time_ns", "q_ref_m"}, a);
      const auto meas = r.columns(std::string(kMeasurement), {"sample_time_ns", "q_m"}, a);
      const Tracking tr = tracking(meas, ref, std::numeric_limits<double>::infinity());
      ASSERT_GT(tr.samples, 1000u) << "actuator " << a << ": too few measurements after 0.5 s";
      EXPECT_LT(tr.median_er, 0.1) << "actuator " << a << " does not follow its reference";
      std::cout << "    actuator " << a << ": " << adc << " AdcFrames, " << cmd
                << " VoltageCommands, " << dac << " DacCommands recorded; median e_r "
                << tr.median_er << ", mean e_r on the 0.5 mm plateau " << tr.plateau_mean_er
                << "\n";
    }
  }
  EXPECT_EQ(r.actuators(std::string(kDacCommand)), (std::vector<uint32_t>{0, 1, 2, 3}));
  uint64_t lost = 0, received = 0;
  for (const auto& l : r.losses()) {
    lost += l.lost;
    received += l.received;
  }
  std::cout << "  recorder on the third host: " << received << " samples, " << lost << " lost\n";
  EXPECT_GT(received, static_cast<uint64_t>(4 * 5 * ticks));
  EXPECT_LE(static_cast<double>(lost), 0.01 * static_cast<double>(received))
      << "the recorder lost more than 1 % across the switch";
}

}  // namespace
