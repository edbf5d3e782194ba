// bench_rig: how close the rig's lockstep loop is to what Cyclone DDS can do on this host.
//
//   1. ddsperf ping/pong (two processes, private domain, the project's loopback configuration
//      from loopback_config_xml() written to a file and passed as CYCLONEDDS_URI): one-way
//      latency (ddsperf reports half the round trip), median and p99.
//   1b. The same ping/pong through hasel::dds (this program forks itself as the pong) with the
//      lockstep streams' QoS and with the real-time control_stream QoS, take + write in a
//      WaitSet thread and in the data-available listener: what the project's layer and a
//      thread wake-up add before any service does work.
//   2. The lockstep rig (five services, rig_lockstep.json on the Fig. 8 ramps): cycles per
//      second and the per-hop latency from the DDS source timestamps (wall clock at each
//      write; the sample times are simulated) along AdcFrame -> Measurement -> VoltageCommand
//      -> DacCommand -> next AdcFrame, matched by sample_time_ns. This process subscribes
//      best-effort (never slows a writer) and joins the start as "bench_driver". [2] with
//      the services' lockstep dispatch (listeners), [2b] the baseline of the same invocation
//      with "dispatch": "waitset", [2c] (informative) [2] with the plant model at the scenario's
//      rtol 1e-6 instead of the services files' 1e-4.
//      The plant's summary gives its model compute per tick.
//   3. The real-time rig at 1 kHz: sensor -> DAC latency (DacCommand write time - AdcFrame
//      sample time, both CLOCK_REALTIME) p50/p99/max, and the plant's own figures.
//
// Targets reported against (not asserted): a lockstep cycle <= 1.5 x (hops per cycle x ddsperf
// median one-way latency); lockstep >= 5x faster than real time at 1 kHz (5000 cycles/s).
//
//   4. (--container-runs N, instead of 1-3) the lockstep rig of [2] as five processes and as
//      one `hasel container` process (the five services as components), N alternating runs
//      each: cycles/s, medians and the ratio container / processes (domains +1 and +10).
//
//   bench_rig [--ddsperf-s 5] [--lockstep-s 3] [--realtime-s 3] [--domain 60]
//             [--security-compare]   also [2s]: [2] under DDS Security, the ratio secured / open
//             [--container-runs N]   only [4]: five processes vs one container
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
#include "hasel/service/runtime.hpp"

namespace fs = std::filesystem;
using nlohmann::json;
using namespace hasel;

namespace {

std::string slurp(const std::string& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

// ddsperf, the services and the hasel pong: stdout + stderr into a log; SIGTERM, then SIGKILL
// after 3 s, on stop() or destruction.
using Child = deploy::ChildProcess;

/// ddsperf from the PATH ("ddsperf" if there is none: its exec fails, status 127).
std::string ddsperf_exe() {
  const std::string p = deploy::find_executable("ddsperf", "");
  return p.empty() ? "ddsperf" : p;
}

struct Stats {
  double p50 = NAN, p99 = NAN, max = NAN;
  size_t n = 0;
};
Stats stats_of(std::vector<double> v) {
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

json summary_of(const std::string& log) {
  const std::string s = slurp(log);
  const auto p = s.rfind(" summary {");
  if (p == std::string::npos) return nullptr;
  const auto e = s.find('\n', p);
  return json::parse(s.substr(p + 9, e == std::string::npos ? std::string::npos : e - p - 9),
                     nullptr, false);
}

// ---------------------------------------------------------------------------------------------
struct DdsperfResult {
  double p50_us = NAN, p99_us = NAN, max_us = NAN;
  long count = 0;
  int intervals = 0;
  bool ok = false;
};

DdsperfResult run_ddsperf(int domain, const std::string& xml_path, double secs,
                          const std::string& dir) {
  setenv("CYCLONEDDS_URI", ("file://" + xml_path).c_str(), 1);
  const std::string d = std::to_string(domain);
  const std::string dur = std::to_string(static_cast<int>(std::ceil(secs)));
  DdsperfResult r;
  {
    Child pong(ddsperf_exe(), {"-i", d, "-D", std::to_string(static_cast<int>(secs) + 15), "pong"},
               dir + "/pong.log");
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
    Child ping(ddsperf_exe(), {"-i", d, "-D", dur, "ping"}, dir + "/ping.log");
    const auto st = ping.wait(secs + 30);
    pong.stop();
    if (!st) {
      std::printf("  ddsperf ping did not finish\n");
      return r;
    }
    if (*st != 0)
      std::printf("  ddsperf ping exit status %d (log %s/ping.log)\n", *st, dir.c_str());
  }
  unsetenv("CYCLONEDDS_URI");
  // "[pid] 2.000  host:pid size 12 mean 16.6us min 10.3us 50% 11.4us 90% 16.2us 99% 27.0us max
  // 12126.6us cnt 29501"
  const std::regex re(
      R"(size \d+ mean ([0-9.]+)us min ([0-9.]+)us 50% ([0-9.]+)us 90% ([0-9.]+)us 99% ([0-9.]+)us max ([0-9.]+)us cnt (\d+))");
  std::vector<double> p50, p99;
  std::istringstream in(slurp(dir + "/ping.log"));
  std::string line;
  int k = 0;
  while (std::getline(in, line)) {
    std::smatch m;
    if (!std::regex_search(line, m, re)) continue;
    if (k++ == 0) continue;  // first interval: warm-up
    p50.push_back(std::stod(m[3]));
    p99.push_back(std::stod(m[5]));
    r.max_us = std::isnan(r.max_us) ? std::stod(m[6]) : std::max(r.max_us, std::stod(m[6]));
    r.count += std::stol(m[7]);
  }
  if (p50.empty()) {
    std::printf("  no ddsperf latency lines in %s/ping.log\n", dir.c_str());
    return r;
  }
  r.intervals = static_cast<int>(p50.size());
  r.p50_us = stats_of(p50).p50;
  r.p99_us = stats_of(p99).p50;
  r.ok = true;
  return r;
}

// ---------------------------------------------------------------------------------------------
struct Stamped {
  int64_t sample_time_ns, source_time_ns, write_ns;
};

class RigRun {
 public:
  // `security_dir`: the material of `hasel security init` (every service under its identity,
  // this process as the operator); "" runs open. composed: the five services as components of
  // one `hasel container` process.
  RigRun(const std::string& cfg_file, int domain, const std::string& tag, double duration_s,
         const std::string& dir, const std::string& dispatch = "listener", double plant_rtol = 0,
         const std::string& security_dir = "", bool composed = false)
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
    adc_ = std::make_unique<R<msg::AdcFrame>>(*pp_);
    meas_ = std::make_unique<R<msg::Measurement>>(*pp_);
    cmd_ = std::make_unique<R<msg::VoltageCommand>>(*pp_);
    dac_ = std::make_unique<R<msg::DacCommand>>(*pp_);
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
        if (!security_dir.empty()) spec.env["HASEL_SECURITY_DIR"] = security_dir;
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
    const auto t = std::chrono::seconds(30);
    if (!adc_->reader.wait_for_writers(1, t) || !meas_->reader.wait_for_writers(1, t) ||
        !cmd_->reader.wait_for_writers(1, t) || !dac_->reader.wait_for_writers(1, t)) {
      std::printf("  services did not come up (logs in %s)\n", dir_.c_str());
      return -1;
    }
    hb_->set_state(hasel_SERVICE_RUNNING);
    const int64_t end = service::monotonic_ns() + static_cast<int64_t>(timeout_s * 1e9);
    int st = -1;
    while (service::monotonic_ns() < end) {
      drain();
      if (auto s = children_[composed_ ? "container" : "plant_simulator"]->wait(0.002)) {
        st = *s;
        break;
      }
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    drain();
    return st;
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

std::map<int64_t, int64_t> by_sample(const std::vector<Stamped>& v) {
  std::map<int64_t, int64_t> m;
  for (const auto& s : v) m.emplace(s.sample_time_ns, s.write_ns);
  return m;
}

void print_stats(const char* name, const Stats& s, double scale, const char* unit) {
  std::printf("  %-34s p50 %8.1f  p99 %8.1f  max %9.1f %s  (n %zu)\n", name, s.p50 * scale,
              s.p99 * scale, s.max * scale, unit, s.n);
}

// ---------------------------------------------------------------------------------------------
// The project's DDS layer alone: ping/pong of AdcFrame -> Measurement with the lockstep QoS
// (reliable, keep-all, partition "sim") and the services' wait pattern (a WaitSet with a
// ReadCondition, take(), write). Separates what hasel::dds costs from what the services do.

dds::Qos pingpong_qos(const std::string& profile) {
  dds::Qos q = dds::qos_for(dds::profile_from_name(profile).value_or(dds::Profile::kLockstep));
  q.partition("sim");
  return q;
}

int run_pong(int domain, const std::string& tag, const std::string& profile,
             const std::string& trigger) {
  dds::LoopbackOptions net;
  net.tag = tag;
  auto pp = dds::make_loopback_participant(domain, net);
  dds::Topic<msg::AdcFrame> in_t(pp);
  dds::DataReader<msg::AdcFrame> in(pp, in_t, pingpong_qos(profile));
  dds::Topic<msg::Measurement> out_t(pp);
  dds::DataWriter<msg::Measurement> out(pp, out_t, pingpong_qos(profile));
  dds::WaitSet ws(pp);
  dds::ReadCondition rc(in);
  std::atomic<int64_t> last{service::monotonic_ns()};
  std::atomic<bool> seen{false};
  const auto answer = [&] {
    for (const auto& f : in.take()) {
      msg::Measurement m{};
      m.seq = f.seq;
      m.sample_time_ns = f.sample_time_ns;
      m.source_time_ns = f.source_time_ns;
      out.write(m);
      last = service::monotonic_ns();
      seen = true;
    }
  };
  if (trigger == "listener") {
    in.on_data_available(answer);
  } else {
    ws.attach(rc);
  }
  while (service::monotonic_ns() - last < (seen ? 3'000'000'000LL : 60'000'000'000LL)) {
    if (trigger == "listener") {
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    } else {
      ws.wait(std::chrono::milliseconds(100));
      answer();
    }
  }
  in.remove_listener();
  return 0;
}

struct PingResult {
  Stats one_way_us;
  bool ok = false;
};

// trigger "waitset": the services' pattern (a thread blocked in a WaitSet takes and writes);
// "listener": take and write in the data-available listener on both sides, as ddsperf does.
PingResult run_ping(int domain, const std::string& tag, const std::string& profile,
                    const std::string& trigger, double secs, const std::string& dir) {
  PingResult r;
  Child pong("/proc/self/exe", {"--pong", std::to_string(domain), tag, profile, trigger},
             dir + "/hasel_pong_" + trigger + ".log");
  dds::LoopbackOptions net;
  net.tag = tag;
  auto pp = dds::make_loopback_participant(domain, net);
  dds::Topic<msg::AdcFrame> out_t(pp);
  dds::DataWriter<msg::AdcFrame> out(pp, out_t, pingpong_qos(profile));
  dds::Topic<msg::Measurement> in_t(pp);
  dds::DataReader<msg::Measurement> in(pp, in_t, pingpong_qos(profile));
  dds::WaitSet ws(pp);
  dds::ReadCondition rc(in);
  ws.attach(rc);
  if (!in.wait_for_writers(1, std::chrono::seconds(30))) {
    std::printf("  hasel pong did not come up (log %s/hasel_pong_%s.log)\n", dir.c_str(),
                trigger.c_str());
    return r;
  }
  while (out.matched_readers() < 1) std::this_thread::sleep_for(std::chrono::milliseconds(2));
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  std::vector<double> half_rtt;
  half_rtt.reserve(static_cast<size_t>(secs * 200000));
  const int64_t end = service::monotonic_ns() + static_cast<int64_t>(secs * 1e9);
  const auto ping = [&](uint64_t k) {
    msg::AdcFrame f{};
    f.seq = k;
    f.sample_time_ns = static_cast<int64_t>(k);
    f.source_time_ns = service::monotonic_ns();  // the send time travels with the ping
    out.write(f);
  };
  if (trigger == "listener") {
    std::mutex mu;
    std::condition_variable cv;
    bool finished = false;
    uint64_t k = 0;
    in.on_data_available([&] {
      for (const auto& m : in.take()) {
        if (m.seq != k) continue;
        const int64_t now = service::monotonic_ns();
        if (k >= 100)
          half_rtt.push_back(static_cast<double>(now - m.source_time_ns) * 1e-3 / 2);  // warm-up
        if (now >= end) {
          std::lock_guard<std::mutex> lk(mu);
          finished = true;
          cv.notify_one();
          return;
        }
        ping(++k);
      }
    });
    ping(0);
    std::unique_lock<std::mutex> lk(mu);
    if (!cv.wait_until(lk,
                       std::chrono::steady_clock::now() + std::chrono::duration<double>(secs + 5),
                       [&] { return finished; })) {
      lk.unlock();
      in.remove_listener();
      std::printf("  hasel ping (listener): no reply to %lu\n", static_cast<unsigned long>(k));
      return r;
    }
    lk.unlock();
    in.remove_listener();
  } else {
    for (uint64_t k = 0; service::monotonic_ns() < end; ++k) {
      const int64_t t0 = service::monotonic_ns();
      ping(k);
      bool got = false;
      while (!got) {
        ws.wait(std::chrono::seconds(2));
        for (const auto& m : in.take()) got = got || m.seq == k;
        if (!got && service::monotonic_ns() - t0 > 2'000'000'000LL) {
          std::printf("  hasel ping: no reply to %lu\n", static_cast<unsigned long>(k));
          return r;
        }
      }
      if (k >= 100)
        half_rtt.push_back(static_cast<double>(service::monotonic_ns() - t0) * 1e-3 /
                           2);  // warm-up
    }
  }
  pong.stop();
  r.one_way_us = stats_of(half_rtt);
  r.ok = r.one_way_us.n > 0;
  return r;
}

struct LockstepResult {
  double cps = NAN, cycle_p50_us = NAN, hop_p50_us = NAN;
};

// The lockstep rig (rig_lockstep.json) with `dispatch` ("listener" or "waitset"): cycles per
// second from the plant's summary and the per-hop latencies from the DDS source timestamps.
LockstepResult run_lockstep(const char* label, const std::string& dispatch, int domain,
                            const std::string& tag, double lockstep_s, const std::string& dir,
                            double plant_rtol = 0, const std::string& security_dir = "",
                            bool composed = false) {
  LockstepResult r;
  // A container's components always wait in their own threads (Shell::listen).
  std::printf("\n[%s] lockstep rig, Fig. 8 ramps, %.1f s simulated (%ld cycles), %s", label,
              lockstep_s, std::lround(lockstep_s / 1e-3) + 1,
              composed ? "one `hasel container` process, waitset dispatch"
                       : ("five processes, dispatch " + dispatch).c_str());
  if (plant_rtol > 0) std::printf(", plant rtol %g (informative)", plant_rtol);
  if (!security_dir.empty()) std::printf(", DDS Security on (%s)", security_dir.c_str());
  std::printf("\n");
  fs::create_directories(dir);
  RigRun rig("rig_lockstep.json", domain, tag, lockstep_s, dir, dispatch, plant_rtol, security_dir,
             composed);
  const int st = rig.run(lockstep_s * 20 + 120);
  if (st != 0) {
    std::printf("  %s exit status %d (log %s)\n", composed ? "container" : "plant", st,
                rig.log("plant_simulator").c_str());
    return r;
  }
  const json ps = rig.summary("plant_simulator");
  if (ps.is_object()) {
    r.cps = ps.value("cycles_per_s", NAN);
    std::printf(
        "  plant: %s ticks in %.2f s wall: %.0f cycles/s (%.2fx real time at 1 kHz); cycle wall "
        "%s\n",
        ps.value("ticks", json()).dump().c_str(), ps.value("wall_s", NAN), r.cps, r.cps / 1000,
        ps.value("cycle_wall", json()).dump().c_str());
    std::printf("  plant model compute per tick (CVODE + sensors): %s, %s CVODE steps in all\n",
                ps.value("step_compute", json()).dump().c_str(),
                ps.value("sim_steps", json()).dump().c_str());
  }
  const auto adc = by_sample(rig.adc), meas = by_sample(rig.meas), cmd = by_sample(rig.cmd),
             dac = by_sample(rig.dac);
  std::vector<double> h1, h2, h3, h4, cyc, all;
  for (auto it = adc.begin(); it != adc.end(); ++it) {
    const int64_t k = it->first;
    auto m = meas.find(k), c = cmd.find(k), d = dac.find(k);
    if (m != meas.end()) h1.push_back((m->second - it->second) * 1e-3);
    if (m != meas.end() && c != cmd.end()) h2.push_back((c->second - m->second) * 1e-3);
    if (c != cmd.end() && d != dac.end()) h3.push_back((d->second - c->second) * 1e-3);
    auto nx = std::next(it);
    if (nx != adc.end()) {
      cyc.push_back((nx->second - it->second) * 1e-3);
      if (d != dac.end()) h4.push_back((nx->second - d->second) * 1e-3);
    }
  }
  for (auto* v : {&h1, &h2, &h3, &h4})
    for (double x : *v) all.push_back(x);
  std::printf(
      "  received: AdcFrame %zu, Measurement %zu, VoltageCommand %zu, DacCommand %zu (best-effort "
      "reader)\n",
      rig.adc.size(), rig.meas.size(), rig.cmd.size(), rig.dac.size());
  std::printf(
      "  per hop, DDS source timestamp of the output - of the input (DDS + the service's work) "
      "[us]:\n");
  print_stats("AdcFrame -> Measurement (sensor)", stats_of(h1), 1, "us");
  print_stats("Measurement -> VoltageCommand (ctl)", stats_of(h2), 1, "us");
  print_stats("VoltageCommand -> DacCommand (amp)", stats_of(h3), 1, "us");
  print_stats("DacCommand -> next AdcFrame (plant)", stats_of(h4), 1, "us");
  print_stats("all hops", stats_of(all), 1, "us");
  print_stats("cycle (AdcFrame k -> k+1)", stats_of(cyc), 1, "us");
  r.hop_p50_us = stats_of(all).p50;
  r.cycle_p50_us = stats_of(cyc).p50;
  return r;
}

/// [4] The lockstep rig as five processes ([2]) and composed in one `hasel container` process
/// ([2d]), `runs` alternating pairs: each run's cycles/s, the medians and their ratio.
int compare_container(int runs, int domain, const std::string& tag, double lockstep_s,
                      const std::string& dir) {
  std::printf("\n[4] lockstep rig: five processes vs one container, %d alternating run(s) each\n",
              runs);
  std::vector<double> mp, ct, mp_cycle, ct_cycle;
  for (int i = 0; i < runs; ++i) {
    const std::string n = std::to_string(i);
    const LockstepResult a = run_lockstep("2", "listener", domain + 1, tag, lockstep_s,
                                          dir + "/lockstep_mp" + n, 0, "", false);
    const LockstepResult b = run_lockstep("2d", "listener", domain + 10, tag, lockstep_s,
                                          dir + "/lockstep_container" + n, 0, "", true);
    if (!std::isnan(a.cps)) mp.push_back(a.cps);
    if (!std::isnan(b.cps)) ct.push_back(b.cps);
    if (!std::isnan(a.cycle_p50_us)) mp_cycle.push_back(a.cycle_p50_us);
    if (!std::isnan(b.cycle_p50_us)) ct_cycle.push_back(b.cycle_p50_us);
  }
  const auto median = [](std::vector<double> v) {
    if (v.empty()) return std::nan("");
    std::sort(v.begin(), v.end());
    return v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
  };
  const auto list = [](const std::vector<double>& v) {
    std::string s;
    for (double x : v) s += (s.empty() ? "" : ", ") + std::to_string(std::lround(x));
    return s;
  };
  std::printf("\n== container vs processes (figures only, nothing asserted)\n");
  std::printf("  five processes: cycles/s %s; median %.0f (%.2fx real time at 1 kHz)\n",
              list(mp).c_str(), median(mp), median(mp) / 1000);
  std::printf("  one container:  cycles/s %s; median %.0f (%.2fx real time at 1 kHz)\n",
              list(ct).c_str(), median(ct), median(ct) / 1000);
  if (mp.empty() || ct.empty()) {
    std::printf("  a run failed (logs in %s)\n", dir.c_str());
    return 1;
  }
  std::printf("  cycle median (AdcFrame k -> k+1), median over the runs: %.1f us / %.1f us\n",
              median(mp_cycle), median(ct_cycle));
  std::printf("  container / processes: %.2fx the cycles/s, %.2fx faster cycle median\n",
              median(ct) / median(mp), median(mp_cycle) / median(ct_cycle));
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc == 6 && std::string(argv[1]) == "--pong")
    return run_pong(std::atoi(argv[2]), argv[3], argv[4], argv[5]);
  double ddsperf_s = 5, lockstep_s = 3, realtime_s = 3;
  int domain = 60, container_runs = 0;
  bool security_compare = false;
  const char* usage =
      "usage: bench_rig [--ddsperf-s 5] [--lockstep-s 3] [--realtime-s 3] [--domain 60] "
      "[--security-compare] [--container-runs N]\n";
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--security-compare") {
      security_compare = true;
      continue;
    }
    if (i + 1 >= argc) {
      std::fprintf(stderr, "bench_rig: %s needs a value\n%s", a.c_str(), usage);
      return 2;
    }
    const char* v = argv[++i];
    if (a == "--ddsperf-s")
      ddsperf_s = std::atof(v);
    else if (a == "--lockstep-s")
      lockstep_s = std::atof(v);
    else if (a == "--realtime-s")
      realtime_s = std::atof(v);
    else if (a == "--domain")
      domain = std::atoi(v);
    else if (a == "--container-runs")
      container_runs = std::atoi(v);
    else {
      std::fprintf(stderr, "bench_rig: unknown option %s\n%s", a.c_str(), usage);
      return 2;
    }
  }
  // The secured run's domain id: Cyclone 0.10's access control parses ids up to 230 only.
  const int secure_domain = domain + 9;
  if (security_compare && secure_domain > 230) {
    std::fprintf(stderr,
                 "bench_rig: --security-compare runs on domain %d (--domain + 9), above the 230 "
                 "DDS Security allows\n",
                 secure_domain);
    return 2;
  }
  const std::string tag = "benchrig-" + std::to_string(getpid());
  const std::string dir = (fs::temp_directory_path() / ("hasel_" + tag)).string();
  fs::create_directories(dir);
  dds::LoopbackOptions net;
  net.tag = tag;
  const std::string xml_path = dir + "/cyclonedds.xml";
  std::ofstream(xml_path) << dds::loopback_config_xml(net);
  std::printf(
      "bench_rig: loopback Cyclone config %s (tag %s), domains %d (ddsperf), %d (lockstep), %d "
      "(realtime), %d-%d (hasel ping/pong); logs in %s\n",
      xml_path.c_str(), tag.c_str(), domain, domain + 1, domain + 2, domain + 3, domain + 6,
      dir.c_str());
  std::printf(
      "  (domains %d, %d: the lockstep baseline with waitset dispatch, the plant at rtol 1e-6)\n",
      domain + 7, domain + 8);
  if (security_compare) std::printf("  (domain %d: [2] under DDS Security)\n", secure_domain);

  if (container_runs > 0) return compare_container(container_runs, domain, tag, lockstep_s, dir);

  // 1. ddsperf
  std::printf(
      "\n[1] ddsperf ping/pong, %.0f s, one-way latency (half round trip), reliable, KS 12 B\n",
      ddsperf_s);
  fs::create_directories(dir + "/ddsperf");
  const DdsperfResult dp = run_ddsperf(domain, xml_path, ddsperf_s, dir + "/ddsperf");
  if (dp.ok)
    std::printf(
        "  one-way latency: median %.1f us, p99 %.1f us (medians over %d 1-s intervals), max %.1f "
        "us, %ld round trips\n",
        dp.p50_us, dp.p99_us, dp.intervals, dp.max_us, dp.count);

  // 1b. the project's DDS layer, same config: the lockstep streams' QoS and the real-time one
  std::printf(
      "\n[1b] hasel::dds ping/pong (AdcFrame -> Measurement: take + write in a WaitSet thread or "
      "in the listener), %.0f s per case, one-way latency (half round trip)\n",
      ddsperf_s);
  PingResult hp, hp_listener;
  int ping_domain = domain + 3;
  for (const char* trigger : {"waitset", "listener"}) {
    for (const char* profile : {"lockstep", "control_stream"}) {
      const PingResult r =
          run_ping(ping_domain++, tag, profile, trigger, ddsperf_s, dir + "/ddsperf");
      if (!r.ok) continue;
      std::printf("  %-8s %-15s one-way median %.1f us, p99 %.1f us, max %.1f us, %zu round trips",
                  trigger, profile, r.one_way_us.p50, r.one_way_us.p99, r.one_way_us.max,
                  r.one_way_us.n);
      if (dp.ok) std::printf(" (%.2fx ddsperf's median)", r.one_way_us.p50 / dp.p50_us);
      std::printf("\n");
      if (std::string(profile) == "lockstep")
        (std::string(trigger) == "listener" ? hp_listener : hp) = r;
    }
  }

  // 2. lockstep: the services as they run (listener dispatch), then the old way (a WaitSet
  // thread woken per input) as the baseline of the same invocation.
  const int kHops =
      4;  // ADC, Measurement, VoltageCommand, DacCommand: sequential DDS hops per cycle
  const LockstepResult ls =
      run_lockstep("2", "listener", domain + 1, tag, lockstep_s, dir + "/lockstep");
  const LockstepResult ls_base =
      run_lockstep("2b", "waitset", domain + 7, tag, lockstep_s, dir + "/lockstep_waitset");
  // Informative: the same loop with the plant model at the scenario's rtol 1e-6 instead of the
  // services files' 1e-4 (closed-loop Fig. 8 in process against rtol 1e-8: stroke within
  // 0.13 um at 1e-4, 4.5 nm at 1e-6; the laser's noise is 1 um), what the fidelity costs.
  // The targets are judged on [2], the rig as deployed.
  const LockstepResult ls_rtol =
      run_lockstep("2c", "listener", domain + 8, tag, lockstep_s, dir + "/lockstep_rtol", 1e-6);
  // 2s. The same as [2] under DDS Security (authentication, access control, encrypted and
  // signed topic data: the material of `hasel security init`), for the ratio secured / open.
  LockstepResult ls_sec;
  if (security_compare) {
    const std::string sec = dir + "/security";
    const std::string cmd = std::string(HASEL_CLI_EXE) + " security init " + sec + " --ca-dir " +
                            dir + "/security-ca >" + dir + "/security-init.log 2>&1";
    if (std::system(cmd.c_str()) != 0) {
      std::printf("\n[2s] hasel security init failed (log %s/security-init.log)\n", dir.c_str());
    } else {
      ls_sec = run_lockstep("2s", "listener", secure_domain, tag, lockstep_s,
                            dir + "/lockstep_secure", 0, sec);
    }
  }
  const double cps = ls.cps, cycle_p50_us = ls.cycle_p50_us, hop_p50_us = ls.hop_p50_us;
  if (!std::isnan(ls.cps) && !std::isnan(ls_base.cps))
    std::printf(
        "\n  listener vs waitset dispatch: %.0f / %.0f cycles/s = %.2fx; per-hop median %.1f / "
        "%.1f us\n",
        ls.cps, ls_base.cps, ls.cps / ls_base.cps, ls.hop_p50_us, ls_base.hop_p50_us);
  if (!std::isnan(ls.cps) && !std::isnan(ls_sec.cps))
    std::printf(
        "  security on vs off: %.0f / %.0f cycles/s = %.2fx; per-hop median %.1f / %.1f us; "
        "cycle median %.1f / %.1f us\n",
        ls_sec.cps, ls.cps, ls_sec.cps / ls.cps, ls_sec.hop_p50_us, ls.hop_p50_us,
        ls_sec.cycle_p50_us, ls.cycle_p50_us);
  if (!std::isnan(ls_rtol.cps))
    std::printf("  plant at rtol 1e-6 (informative): %.0f cycles/s, cycle median %.1f us\n",
                ls_rtol.cps, ls_rtol.cycle_p50_us);

  // 3. realtime
  std::printf("\n[3] real-time rig at 1 kHz, %.1f s\n", realtime_s);
  Stats rt;
  {
    fs::create_directories(dir + "/realtime");
    RigRun rig("rig_realtime.json", domain + 2, tag, realtime_s, dir + "/realtime");
    const int st = rig.run(realtime_s * 5 + 60);
    if (st != 0) {
      std::printf("  plant exit status %d (log %s)\n", st, rig.log("plant_simulator").c_str());
    } else {
      // The first DacCommand computed from each AdcFrame (the amplifier's period timer also
      // re-sends the last command, with that frame's older source time).
      std::map<int64_t, int64_t> first_dac;
      for (const auto& d : rig.dac) first_dac.emplace(d.source_time_ns, d.write_ns);
      std::vector<double> lat;
      for (const auto& a : rig.adc) {
        auto it = first_dac.find(a.sample_time_ns);
        if (it != first_dac.end()) lat.push_back((it->second - a.sample_time_ns) * 1e-6);
      }
      rt = stats_of(lat);
      print_stats("sensor -> DAC (AdcFrame -> DacCommand write)", rt, 1, "ms");
      const json ps = summary_of(rig.log("plant_simulator"));
      if (ps.is_object())
        std::printf(
            "  plant: %.1f ticks/s; adc_to_dac (at the plant) %s; deadline misses %s; schedule "
            "lateness %s\n",
            ps.value("cycles_per_s", NAN), ps.value("adc_to_dac", json()).dump().c_str(),
            ps.value("deadline_misses", json()).dump().c_str(),
            ps.value("schedule_lateness", json()).dump().c_str());
      const json cs = summary_of(rig.log("controller"));
      if (cs.is_object()) std::printf("  controller: %s\n", cs.dump().c_str());
    }
  }

  // Summary against the targets.
  std::printf("\n== summary (figures only, nothing asserted)\n");
  if (dp.ok) std::printf("  ddsperf one-way median %.1f us, p99 %.1f us\n", dp.p50_us, dp.p99_us);
  if (hp.ok)
    std::printf(
        "  hasel::dds ping/pong (lockstep QoS, waitset) one-way median %.1f us, p99 %.1f us\n",
        hp.one_way_us.p50, hp.one_way_us.p99);
  if (hp_listener.ok)
    std::printf(
        "  hasel::dds ping/pong (lockstep QoS, listener) one-way median %.1f us, p99 %.1f us\n",
        hp_listener.one_way_us.p50, hp_listener.one_way_us.p99);
  if (!std::isnan(hop_p50_us)) {
    std::printf("  lockstep per-hop median %.1f us", hop_p50_us);
    if (dp.ok) std::printf(" = %.2fx the ddsperf median", hop_p50_us / dp.p50_us);
    std::printf("\n");
  }
  if (!std::isnan(cycle_p50_us)) {
    std::printf("  lockstep cycle median %.1f us (%.0f cycles/s overall)\n", cycle_p50_us, cps);
    if (dp.ok) {
      const double target = 1.5 * kHops * dp.p50_us;
      std::printf("  target 1: cycle <= 1.5 x %d hops x %.1f us = %.1f us: %s (%.2fx the target)\n",
                  kHops, dp.p50_us, target, cycle_p50_us <= target ? "MET" : "NOT MET",
                  cycle_p50_us / target);
    }
  }
  if (!std::isnan(cps))
    std::printf("  target 2: >= 5x real time at 1 kHz (5000 cycles/s): %.0f cycles/s = %.2fx: %s\n",
                cps, cps / 1000, cps >= 5000 ? "MET" : "NOT MET");
  if (!std::isnan(ls.cps) && !std::isnan(ls_sec.cps))
    std::printf("  lockstep with DDS Security: %.0f cycles/s = %.2fx the open rig's %.0f\n",
                ls_sec.cps, ls_sec.cps / ls.cps, ls.cps);
  if (rt.n)
    std::printf("  real time 1 kHz sensor -> DAC: p50 %.3f ms, p99 %.3f ms, max %.3f ms\n", rt.p50,
                rt.p99, rt.max);
  return 0;
}
