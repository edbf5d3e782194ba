// One multi-actuator rig run for bench_fleet and tests/fleet: the recorder and the five
// services as child processes on one loopback domain and discovery tag, sharing one config
// file (a deploy/services file with `actuator_count`), the plant waiting for the recorder.
// After the plant has exited: the services' exit summaries and the recording (per-actuator
// columns, losses by sequence gaps per instance). Header-only; needs the executables' paths.
#pragma once

#include <signal.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "hasel/control/closed_loop.hpp"
#include "hasel/control/config_files.hpp"
#include "hasel/deploy/process.hpp"
#include "hasel/recording/reader.hpp"
#include "hasel/service/runtime.hpp"

namespace hasel::fleet {

namespace fs = std::filesystem;
using nlohmann::json;

inline std::string slurp(const std::string& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

/// The JSON of the last "<instance> summary {...}" line of a log (of an instance of `kind`
/// when given), or null.
inline json summary_of(const std::string& log, const std::string& kind = "") {
  return deploy::summary_in_log(log, kind);
}

/// A service process of a run: stdout + stderr into `log`; stop() and the destructor send
/// SIGTERM, then SIGKILL after 5 s; dies with its parent.
struct Child : deploy::ChildProcess {
  Child(const std::string& exe, const std::vector<std::string>& args, const std::string& log)
      : deploy::ChildProcess(exe, args, log, 5) {}
};

struct Executables {
  std::string reference_generator, sensor_acquisition, controller, amplifier_output,
      plant_simulator, recorder;
  std::string hasel;  ///< for a composed run (`hasel container`)
};

/// The build's executables: the including target gets HASEL_<PROGRAM>_EXE for the five
/// services, the recorder and hasel from hasel_fleet_executables() (tools/bench_fleet).
inline Executables built_executables() {
  return {HASEL_REFERENCE_GENERATOR_EXE,
          HASEL_SENSOR_ACQUISITION_EXE,
          HASEL_CONTROLLER_EXE,
          HASEL_AMPLIFIER_OUTPUT_EXE,
          HASEL_PLANT_SIMULATOR_EXE,
          HASEL_RECORDER_EXE,
          HASEL_HASEL_EXE};
}

inline const std::vector<std::string>& service_kinds() {
  static const std::vector<std::string> k{"reference_generator", "sensor_acquisition", "controller",
                                          "amplifier_output"};
  return k;
}

/// deploy/services/<file> with scenario and controller paths made absolute.
inline json rig_config(const std::string& source_dir, const std::string& file) {
  const std::string dir = source_dir + "/deploy/services/";
  json j = json::parse(slurp(dir + file));
  for (const char* k : {"scenario", "controller_file"}) {
    j[k] = fs::absolute(dir + j[k].get<std::string>()).lexically_normal().string();
  }
  return j;
}

class FleetRun {
 public:
  /// cfg: the rig configuration (actuator_count etc. already set). record: run the recorder
  /// (the plant then waits for it).
  /// composed: the five services as components of one `hasel container` process (its log is
  /// every kind's log), else a process each.
  FleetRun(const Executables& exe, const std::string& name, int domain, json cfg,
           bool record = true, bool composed = false)
      : exe_(exe),
        composed_(composed),
        domain_(domain),
        tag_(name + "-" + std::to_string(getpid())),
        cfg_(std::move(cfg)) {
    dir_ = (fs::temp_directory_path() / ("hasel_fleet_" + tag_)).string();
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    if (record) cfg_["plant_simulator"]["wait_for"] = json::array({"recorder"});
    cfg_path_ = dir_ + "/rig.json";
    std::ofstream(cfg_path_) << cfg_.dump(2);
    const std::vector<std::string> common{"--domain", std::to_string(domain_), "--tag", tag_};
    if (record) {
      auto args = common;
      for (const char* a : {"-o", "", "--partition", "sim", "--status-ms", "0", "--overwrite"})
        args.push_back(a);
      args[5] = db();
      recorder_ = std::make_unique<Child>(exe_.recorder, args, log("recorder"));
    }
    const std::map<std::string, std::string> paths{
        {"reference_generator", exe_.reference_generator},
        {"sensor_acquisition", exe_.sensor_acquisition},
        {"controller", exe_.controller},
        {"amplifier_output", exe_.amplifier_output}};
    if (composed_) {
      if (exe_.hasel.empty()) throw std::runtime_error("FleetRun: composed needs the hasel path");
      plant_ = std::make_unique<Child>(
          exe_.hasel,
          std::vector<std::string>{"container", "--services",
                                   "reference_generator,sensor_acquisition,controller,"
                                   "amplifier_output,plant_simulator",
                                   "--config", cfg_path_, "--domain", std::to_string(domain_),
                                   "--tag", tag_},
          log("container"));
      return;
    }
    for (const auto& k : service_kinds()) children_[k] = spawn(paths.at(k), k);
    plant_ = spawn(exe_.plant_simulator, "plant_simulator");
  }
  ~FleetRun() {
    children_.clear();
    plant_.reset();
    recorder_.reset();
    if (!keep) {
      std::error_code ec;
      fs::remove_all(dir_, ec);
    }
  }

  /// Waits for the plant (its exit status, nullopt on timeout), then ends the services (they
  /// stop with the plant, or on SIGTERM after 2 s) and the recorder (SIGTERM after 0.5 s).
  std::optional<int> finish(double timeout_s) {
    const auto st = plant_->wait(timeout_s);
    for (auto& [k, c] : children_) {
      c->wait(2);  // lockstep: they end with the plant; realtime amplifier_output keeps guarding
      c->stop();
    }
    if (recorder_) {
      std::this_thread::sleep_for(std::chrono::milliseconds(500));
      recorder_->stop(SIGTERM, 10);
    }
    return st;
  }

  std::string log(const std::string& kind) const {
    const bool in_container = composed_ && kind != "recorder";
    return dir_ + "/" + (in_container ? std::string("container") : kind) + ".log";
  }
  json summary(const std::string& kind) const { return summary_of(log(kind), kind); }
  std::string db() const { return dir_ + "/rec.db"; }
  const std::string& dir() const { return dir_; }
  const json& config() const { return cfg_; }
  std::string logs(size_t max_chars = 2000) const {
    std::string s;
    for (const char* k : {"plant_simulator", "reference_generator", "sensor_acquisition",
                          "controller", "amplifier_output", "recorder"}) {
      s += std::string("---- ") + k + "\n" + slurp(log(k)).substr(0, max_chars) + "\n";
    }
    return s;
  }
  bool keep = false;  ///< keep the run folder (logs, recording)

 private:
  std::unique_ptr<Child> spawn(const std::string& exe, const std::string& kind) {
    return std::make_unique<Child>(exe,
                                   std::vector<std::string>{"--config", cfg_path_, "--domain",
                                                            std::to_string(domain_), "--tag", tag_},
                                   log(kind));
  }
  Executables exe_;
  bool composed_ = false;
  int domain_;
  std::string tag_, dir_, cfg_path_;
  json cfg_;
  std::unique_ptr<Child> recorder_, plant_;
  std::map<std::string, std::unique_ptr<Child>> children_;
};

/// One actuator's lockstep trace from a recording: truth q, reference and command at the same
/// sample times.
struct Trace {
  std::vector<double> t, q, qr, v;
};

inline Trace trace_of(const recording::RecordingReader& r, uint32_t actuator) {
  const auto truth =
      r.columns("hasel/sim/truth", {"sample_time_ns", "q_m"}, actuator, std::string("sim"));
  const auto ref = r.columns("hasel/eng/reference", {"sample_time_ns", "q_ref_m"}, actuator);
  const auto cmd = r.columns("hasel/eng/voltage_command", {"sample_time_ns", "v_cmd_V"}, actuator);
  std::map<int64_t, double> rm, cm;
  for (size_t i = 0; i < ref[0].size(); ++i) rm[static_cast<int64_t>(ref[0][i])] = ref[1][i];
  for (size_t i = 0; i < cmd[0].size(); ++i) cm[static_cast<int64_t>(cmd[0][i])] = cmd[1][i];
  Trace tr;
  for (size_t i = 0; i < truth[0].size(); ++i) {
    const auto ts = static_cast<int64_t>(truth[0][i]);
    if (!rm.count(ts) || !cm.count(ts)) continue;
    tr.t.push_back(static_cast<double>(ts) * 1e-9);
    tr.q.push_back(truth[1][i]);
    tr.qr.push_back(rm[ts]);
    tr.v.push_back(cm[ts]);
  }
  return tr;
}

/// Real time: |q - q_ref| / 0.5 mm over reference time [t0, t1) (the Fig. 8 0.5 mm plateau is
/// [1.0, 1.5) s after 0.5 s of settling), truth matched to the latest reference: mean, median
/// and the number of samples.
struct PlateauError {
  double mean = NAN, median = NAN;
  int n = 0;
};
inline PlateauError realtime_plateau_er(const recording::RecordingReader& r, uint32_t actuator,
                                        double t0 = 1.0, double t1 = 1.5) {
  const auto truth =
      r.columns("hasel/sim/truth", {"sample_time_ns", "q_m"}, actuator, std::string("sim"));
  const auto ref = r.columns("hasel/eng/reference", {"sample_time_ns", "q_ref_m"}, actuator);
  PlateauError out;
  if (ref[0].empty()) return out;
  const double r0 = ref[0].front();
  std::vector<double> er;
  size_t j = 0;
  for (size_t i = 0; i < truth[0].size(); ++i) {
    while (j + 1 < ref[0].size() && ref[0][j + 1] <= truth[0][i]) ++j;
    const double tr = (truth[0][i] - r0) * 1e-9;
    if (tr >= t0 && tr < t1) er.push_back(std::fabs(truth[1][i] - ref[1][j]) / 0.5e-3);
  }
  out.n = static_cast<int>(er.size());
  if (er.empty()) return out;
  double sum = 0;
  for (double e : er) sum += e;
  out.mean = sum / static_cast<double>(er.size());
  std::nth_element(er.begin(), er.begin() + static_cast<std::ptrdiff_t>(er.size() / 2), er.end());
  out.median = er[er.size() / 2];
  return out;
}

/// Samples lost by sequence gaps (all streams) and, per actuator instance, of the per-actuator
/// topics (key "actuator_id=<a>").
struct Loss {
  uint64_t total = 0, received = 0;
  std::map<std::string, uint64_t> by_key;
};
inline Loss losses_of(const recording::RecordingReader& r) {
  Loss l;
  for (const auto& s : r.losses()) {
    l.total += s.lost;
    l.received += s.received;
    l.by_key[s.key] += s.lost;
  }
  return l;
}

}  // namespace hasel::fleet
