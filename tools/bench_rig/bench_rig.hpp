// bench_rig's parts (see bench_rig.cpp for what it measures): the helpers its stages share,
// the rig it runs (RigRun: the five services, or one container, and a best-effort driver that
// records the DDS source timestamps), and the stages in pingpong.cpp and lockstep.cpp.
#pragma once

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <optional>
#include <regex>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "hasel/dds/dds.hpp"
#include "hasel/deploy/process.hpp"
#include "hasel/deploy/realtime.hpp"
#include "hasel/service/runtime.hpp"

namespace bench {

namespace fs = std::filesystem;
using nlohmann::json;
using namespace hasel;

inline std::string slurp(const std::string& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// ddsperf, the services and the hasel pong: stdout + stderr into a log; SIGTERM, then SIGKILL
// after 3 s, on stop() or destruction.
using Child = deploy::ChildProcess;

/// ddsperf from the PATH ("ddsperf" if there is none: its exec fails, status 127).
inline std::string ddsperf_exe() {
  const std::string p = deploy::find_executable("ddsperf", "");
  return p.empty() ? "ddsperf" : p;
}

struct Stats {
  double p50 = NAN, p99 = NAN, max = NAN;
  size_t n = 0;
};
inline Stats stats_of(std::vector<double> v) {
  Stats s;
  s.n = v.size();
  if (v.empty()) return s;
  std::sort(v.begin(), v.end());
  auto q = [&](double p) {
    return v[std::min(v.size() - 1, static_cast<size_t>(p * (v.size() - 1) + 0.5))];
  };
  s.p50 = q(0.5);
  s.p99 = q(0.99);
  s.max = v.back();
  return s;
}

inline json summary_of(const std::string& log) { return deploy::summary_in_log(log); }

inline void print_stats(const char* name, const Stats& s, double scale, const char* unit) {
  std::printf("  %-34s p50 %8.1f  p99 %8.1f  max %9.1f %s  (n %zu)\n", name, s.p50 * scale,
              s.p99 * scale, s.max * scale, unit, s.n);
}

struct DdsperfResult {
  double p50_us = NAN, p99_us = NAN, max_us = NAN;
  long count = 0;
  int intervals = 0;
  bool ok = false;
};
/// [1] ddsperf ping/pong on `domain` with the Cyclone XML at xml_path (logs in dir).
DdsperfResult run_ddsperf(int domain, const std::string& xml_path, double secs,
                          const std::string& dir);

struct PingResult {
  Stats one_way_us;
  bool ok = false;
};
/// [1b] The pong side (this program re-executed with --pong): answers until 3 s of silence.
int run_pong(int domain, const std::string& tag, const std::string& profile,
             const std::string& trigger);
/// [1b] The ping side: one-way latency through hasel::dds with the QoS profile `profile`.
PingResult run_ping(int domain, const std::string& tag, const std::string& profile,
                    const std::string& trigger, double secs, const std::string& dir);

// CPU time (user + system, s) of process `pid` so far; 0 if gone.
inline double process_cpu_s(pid_t pid) { return deploy::process_cpu_s(pid).value_or(0.0); }

// The host's CPU counters (/proc/stat, all CPUs, in clock ticks): busy (not idle, not iowait)
// and total.
struct HostCpu {
  double busy = 0, total = 0;
};
inline HostCpu host_cpu() {
  std::istringstream in(slurp("/proc/stat"));
  std::string cpu;
  in >> cpu;  // "cpu": the sum over all CPUs
  HostCpu h;
  double v;
  for (int i = 0; i < 8 && in >> v; ++i) {
    h.total += v;
    if (i != 3 && i != 4) h.busy += v;  // 3 idle, 4 iowait
  }
  return h;
}
// The busy share of the host's CPUs between two readings, in cores (busy / total x CPUs).
inline double busy_cores(const HostCpu& a, const HostCpu& b) {
  const double total = b.total - a.total;
  if (total <= 0) return NAN;
  return (b.busy - a.busy) / total * static_cast<double>(sysconf(_SC_NPROCESSORS_ONLN));
}

struct Stamped {
  int64_t sample_time_ns, source_time_ns, write_ns;
};

class RigRun {
 public:
  // `security_dir`: the material of `hasel security init` (every service under its identity,
  // this process as the operator); "" runs open. composed: the five services as components of
  // one `hasel container` process. observe_loop false: this process does not read the loop's
  // four topics (each write then reaches no reader outside the rig; nothing is received).
  RigRun(const std::string& cfg_file, int domain, const std::string& tag, double duration_s,
         const std::string& dir, const std::string& dispatch = "listener", double plant_rtol = 0,
         const std::string& security_dir = "", bool composed = false,
         const std::string& realtime_options = "", bool observe_loop = true)
      : dir_(dir), composed_(composed) {
    const std::string base = std::string(HASEL_SOURCE_DIR) + "/deploy/services/";
    json cfg = json::parse(slurp(base + cfg_file));
    for (const char* k : {"scenario", "controller_file"})
      cfg[k] = fs::absolute(base + cfg[k].get<std::string>()).lexically_normal().string();
    cfg["plant_simulator"]["duration_s"] = duration_s;
    cfg["plant_simulator"]["wait_for"] = json::array({"bench_driver"});
    cfg["dispatch"] = dispatch;
    if (plant_rtol > 0) cfg["plant_simulator"]["rtol"] = plant_rtol;  // the model's CVODE tolerance
    mode_ = cfg.value("mode", "lockstep") == "realtime" ? service::Mode::kRealtime
                                                        : service::Mode::kLockstep;
    const std::string cfg_path = dir + "/rig.json";
    std::ofstream(cfg_path) << cfg.dump(2);
    dds::LoopbackOptions net;
    net.tag = tag;
    if (!security_dir.empty()) net.security = dds::security_files(security_dir, "operator");
    pp_ = std::make_unique<dds::DomainParticipant>(dds::make_loopback_participant(domain, net));
    hb_ = std::make_unique<service::HeartbeatPublisher>(*pp_, "bench_driver");
    if (observe_loop) {
      adc_ = std::make_unique<R<msg::AdcFrame>>(*pp_);
      meas_ = std::make_unique<R<msg::Measurement>>(*pp_);
      cmd_ = std::make_unique<R<msg::VoltageCommand>>(*pp_);
      dac_ = std::make_unique<R<msg::DacCommand>>(*pp_);
    }
    const std::vector<std::string> args{"--config", cfg_path, "--domain", std::to_string(domain),
                                        "--tag",    tag};
    const std::pair<const char*, const char*> exes[] = {
        {"reference_generator", HASEL_REFERENCE_GENERATOR_EXE},
        {"sensor_acquisition", HASEL_SENSOR_ACQUISITION_EXE},
        {"controller", HASEL_CONTROLLER_EXE},
        {"amplifier_output", HASEL_AMPLIFIER_OUTPUT_EXE},
        {"plant_simulator", HASEL_PLANT_SIMULATOR_EXE}};
    if (composed_) {
      std::vector<std::string> cargs{"container", "--services"};
      std::string list;
      for (const auto& [k, exe] : exes) list += (list.empty() ? "" : ",") + std::string(k);
      cargs.push_back(list);
      cargs.insert(cargs.end(), args.begin(), args.end());
      children_["container"] = std::make_unique<Child>(HASEL_CLI_EXE, cargs, log("container"));
    } else {
      for (const auto& [k, exe] : exes) {
        deploy::ProcessSpec spec;
        spec.name = k;
        spec.exe = exe;
        spec.args = args;
        spec.log_file = log(k);
        // As `hasel launch` does: each service only its own identity's folder.
        if (!security_dir.empty())
          spec.env["HASEL_SECURITY_IDENTITY_DIR"] = (fs::path(security_dir) / k).string();
        // `realtime_options`: the HASEL_REALTIME of a deployment (deploy/realtime.hpp).
        if (!realtime_options.empty()) spec.env[deploy::kRealtimeEnv] = realtime_options;
        children_[k] = std::make_unique<Child>(spec);
      }
    }
  }
  /// The log of service `k` (composed: the container's, which holds every component's lines).
  std::string log(const std::string& k) const {
    return dir_ + "/" + (composed_ ? std::string("container") : k) + ".log";
  }
  /// The summary of the service `kind` (actuator 0) from its log.
  json summary(const std::string& kind) const {
    const std::string s = slurp(log(kind));
    const std::string key = "\n" + kind + "-0 summary {";
    const auto p = ("\n" + s).rfind(key);
    if (p == std::string::npos) return nullptr;
    const auto b = p + key.size() - 2;  // the "{" in s
    const auto e = s.find('\n', b);
    return json::parse(s.substr(b, e == std::string::npos ? std::string::npos : e - b), nullptr,
                       false);
  }

  // Joins, records until the plant exits; returns its exit status (-1 on timeout).
  int run(double timeout_s) {
    if (!joined()) return -1;
    start();
    return finish(timeout_s);
  }
  // The services' writers matched (30 s at most); false, and says so, when they are not.
  // Without the readers: true (the plant waits for its peers and this driver anyway).
  bool joined() {
    if (!adc_) return true;
    const auto t = std::chrono::seconds(30);
    if (!adc_->reader.wait_for_writers(1, t) || !meas_->reader.wait_for_writers(1, t) ||
        !cmd_->reader.wait_for_writers(1, t) || !dac_->reader.wait_for_writers(1, t)) {
      std::printf("  services did not come up (logs in %s)\n", dir_.c_str());
      return false;
    }
    return true;
  }
  // The plant waits for this driver's RUNNING (its wait_for), then runs its duration.
  void start() { hb_->set_state(hasel_SERVICE_RUNNING); }
  // Records until the plant exits; its exit status (-1 on timeout). `during`, when set, is
  // called between drains until it returns false.
  int finish(double timeout_s, const std::function<bool()>& during = {}) {
    const int64_t end = service::monotonic_ns() + static_cast<int64_t>(timeout_s * 1e9);
    int st = -1;
    bool call = static_cast<bool>(during);
    while (service::monotonic_ns() < end) {
      drain();
      if (call) call = during();
      if (auto s = children_[composed_ ? "container" : "plant_simulator"]->wait(0.002)) {
        st = *s;
        break;
      }
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    drain();
    return st;
  }
  // CPU time (user + system, s) the service processes have used so far (those still running).
  double services_cpu_s() const {
    double s = 0;
    for (const auto& [k, c] : children_) s += process_cpu_s(c->pid());
    return s;
  }

  std::vector<Stamped> adc, meas, cmd, dac;

 private:
  template <typename T>
  struct R {
    explicit R(dds::DomainParticipant& pp)
        : topic(pp),
          reader(pp, topic,
                 dds::topic_qos<T>("sim").best_effort().keep_all().volatile_durability()) {}
    dds::Topic<T> topic;
    dds::DataReader<T> reader;
  };
  template <typename T>
  void take(R<T>& r, std::vector<Stamped>& out) {
    for (const auto& s : r.reader.take_with_info())
      if (s.info.valid_data)
        out.push_back({s.data.sample_time_ns, s.data.source_time_ns, s.info.source_timestamp_ns});
  }
  void drain() {
    if (!adc_) return;
    take(*adc_, adc);
    take(*meas_, meas);
    take(*cmd_, cmd);
    take(*dac_, dac);
  }

  std::string dir_;
  bool composed_ = false;
  service::Mode mode_;
  std::unique_ptr<dds::DomainParticipant> pp_;
  std::unique_ptr<service::HeartbeatPublisher> hb_;
  std::unique_ptr<R<msg::AdcFrame>> adc_;
  std::unique_ptr<R<msg::Measurement>> meas_;
  std::unique_ptr<R<msg::VoltageCommand>> cmd_;
  std::unique_ptr<R<msg::DacCommand>> dac_;
  std::map<std::string, std::unique_ptr<Child>> children_;
};

struct LockstepResult {
  double cps = NAN, cycle_p50_us = NAN, hop_p50_us = NAN;
};
/// [2] The lockstep rig (rig_lockstep.json) with `dispatch` ("listener" or "waitset"): cycles
/// per second from the plant's summary and the per-hop latencies from the DDS source timestamps.
LockstepResult run_lockstep(const char* label, const std::string& dispatch, int domain,
                            const std::string& tag, double lockstep_s, const std::string& dir,
                            double plant_rtol = 0, const std::string& security_dir = "",
                            bool composed = false, bool observe_loop = true);
/// [3] The sensor -> DAC latency of a real-time run (ms): for each AdcFrame, its first
/// DacCommand's write time minus the frame's sample time (both CLOCK_REALTIME).
Stats sensor_to_dac_ms(const RigRun& rig);
/// [5] The DDS Security cost at 1 kHz: the host idle, then the real-time rig open and secured
/// (domains `domain` + 11 and `secure_domain`), `secs` each: CPU and latency.
int compare_security_cost(int domain, int secure_domain, const std::string& tag, double secs,
                          const std::string& dir);
/// [4] Five processes vs one container, `runs` alternating pairs.
/// [6] (--host-stalls): how late the host wakes a SCHED_FIFO 99 thread per CPU with no rig and
/// while the real-time rig runs under the real-time options.
int compare_host_stalls(int domain, const std::string& tag, double secs, const std::string& dir);
int compare_container(int runs, int domain, const std::string& tag, double lockstep_s,
                      const std::string& dir);

}  // namespace bench
