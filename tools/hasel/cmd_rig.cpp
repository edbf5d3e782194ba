// hasel rig: the main job of the distributed rig. Starts the recorder and the five services
// (reference_generator, sensor_acquisition, controller, amplifier_output, plant_simulator) as
// child processes on one loopback DDS domain with a discovery tag, runs the scenario of the rig
// configuration (default deploy/services/rig_lockstep.json: Fig. 8 ramps, IDA-PBC + IA, in
// lockstep), waits until the plant ends, stops the recorder, exports the recording to the
// experiment CSV (+ .meta.json) and prints the tracking metrics computed from that CSV.
//
//   <out-dir>/<name>.db          the recording (SQLite, services/recorder/README.md)
//   <out-dir>/<name>.csv         its export (+ .meta.json with "scenario", "controller_file")
//   <out-dir>/<name>.rig.json    the rig configuration the services ran with
//   <out-dir>/<name>.logs/*.log  one log per process
//   <out-dir>/<name>.cyclonedds.xml  the Cyclone configuration (loopback, the run's tag) an
//                                outside tool needs to join: CYCLONEDDS_URI=file://<it>
// --dashboard also starts `hasel dashboard` on the run's domain and tag (cmd_dashboard.cpp).
// Processes are started and stopped with the helpers of `hasel launch` (hasel/deploy/process.hpp).
//
// The plant waits for the recorder's RUNNING heartbeat (it is added to plant_simulator.wait_for)
// so the recording starts at tick 0. Any process exiting with a non-zero status (or the
// recorder exiting early, or the overall timeout) stops the others and fails the command with
// the process, its status and the tail of its log. No DDS in this process: only processes.
#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "commands.hpp"
#include "hasel/dds/domain_participant.hpp"
#include "hasel/deploy/data_dir.hpp"
#include "hasel/deploy/process.hpp"
#include "hasel/io/experiment_csv.hpp"
#include "hasel/recording/export.hpp"
#include "hasel/recording/reader.hpp"

namespace hasel::cli {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;
using Clock = std::chrono::steady_clock;

struct RigArgs {
  std::string config = deploy::deploy_path("services/rig_lockstep.json");
  std::string scenario, controller;
  double duration_s = 0;
  int domain = 42;
  std::string tag;
  std::string out_dir = "results";
  std::string name = "rig_fig8";
  std::string bin_dir;
  int64_t seed = -1;
  double timeout_s = 900;
  double progress_s = 2;
  bool dashboard = false;
  int dashboard_port = 8642;
};

std::string slurp(const std::string& path) { return deploy::read_file(path); }

std::string tail_of(const std::string& path, std::size_t lines) {
  const std::string s = slurp(path);
  std::size_t p = s.size();
  for (std::size_t n = 0; n <= lines && p > 0;) {
    --p;
    if (s[p] == '\n') ++n;
  }
  return s.substr(p == 0 ? 0 : p + 1);
}

json summary_of(const std::string& log) { return deploy::summary_in_log(log); }

using Child = deploy::ChildProcess;

std::unique_ptr<Child> spawn(const std::string& name, const std::string& exe,
                             const std::vector<std::string>& args, const std::string& log) {
  deploy::ProcessSpec spec;
  spec.name = name;
  spec.exe = exe;
  spec.args = args;
  spec.log_file = log;
  return std::make_unique<Child>(spec);
}

std::string abs_from(const fs::path& base, const std::string& p) {
  return fs::absolute(fs::path(p).is_absolute() ? fs::path(p) : base / p).lexically_normal().string();
}

[[noreturn]] void fail(const std::string& what, const Child* c) {
  if (c) {
    std::fprintf(stderr, "---- last lines of %s ----\n%s----\n", c->log_file().c_str(),
                 tail_of(c->log_file(), 15).c_str());
  }
  throw std::runtime_error(what);
}

void run_rig(const RigArgs& a) {
  // Configuration: every path absolute so the file can live anywhere.
  const fs::path cfg_dir = fs::absolute(a.config).parent_path();
  json cfg = json::parse(slurp(a.config), nullptr, false);
  if (cfg.is_discarded() || !cfg.is_object())
    throw std::runtime_error(a.config + ": not a JSON object (or missing)");
  for (const char* k : {"scenario", "controller_file", "model"}) {
    if (cfg.contains(k) && cfg[k].is_string()) cfg[k] = abs_from(cfg_dir, cfg[k].get<std::string>());
  }
  for (auto& [sec, v] : cfg.items()) {
    if (!v.is_object()) continue;
    for (const char* k : {"scenario", "controller_file", "model"}) {
      if (v.contains(k) && v[k].is_string()) v[k] = abs_from(cfg_dir, v[k].get<std::string>());
    }
    (void)sec;
  }
  if (!a.scenario.empty()) cfg["scenario"] = fs::absolute(a.scenario).lexically_normal().string();
  if (!a.controller.empty())
    cfg["controller_file"] = fs::absolute(a.controller).lexically_normal().string();
  const std::string tag = a.tag.empty() ? "rig-" + std::to_string(getpid()) : a.tag;
  cfg["domain_id"] = a.domain;
  cfg["tag"] = tag;
  json& plant = cfg["plant_simulator"];
  if (a.duration_s > 0) plant["duration_s"] = a.duration_s;
  if (a.seed >= 0) plant["seed"] = a.seed;
  json wait_for = plant.value("wait_for", json::array());
  wait_for.push_back("recorder");
  plant["wait_for"] = wait_for;
  const std::string scenario = cfg.value("scenario", "");
  const std::string controller = cfg.value("controller_file", "");
  const std::string mode = cfg.value("mode", "lockstep");
  double duration = plant.value("duration_s", 0.0);
  if (duration <= 0 && !scenario.empty()) {
    const json sj = json::parse(slurp(scenario), nullptr, false);
    if (sj.is_object() && sj.contains("duration_s")) duration = sj["duration_s"].get<double>();
    if (duration <= 0 && sj.is_object() && sj.contains("reference")) {
      for (const auto& s : sj["reference"]) duration += s.value("duration_s", 0.0);
    }
  }
  const double period = cfg.value("period_s", 1e-3);
  const double peer_timeout = cfg.value("peer_timeout_s", 5.0);

  // Executables.
  const std::string bin = a.bin_dir.empty() ? deploy::services_dir_beside_self() : a.bin_dir;
  const std::vector<std::string> kinds = {"recorder", "reference_generator", "sensor_acquisition",
                                          "controller", "amplifier_output", "plant_simulator"};
  std::map<std::string, std::string> exe;
  for (const auto& k : kinds) {
    exe[k] = deploy::find_executable(k, bin, /*search_path=*/false);
    if (exe[k].empty())
      throw std::runtime_error(k + ": executable not found under " + bin +
                               " (build the services, or pass --bin-dir)");
  }

  // Output files.
  fs::create_directories(a.out_dir);
  const fs::path out = fs::absolute(a.out_dir);
  const std::string db = (out / (a.name + ".db")).string();
  const std::string csv = (out / (a.name + ".csv")).string();
  const std::string cfg_path = (out / (a.name + ".rig.json")).string();
  const fs::path logs = out / (a.name + ".logs");
  fs::create_directories(logs);
  for (const std::string& f : {db, db + "-wal", db + "-shm", csv, io::meta_path_for(csv)}) {
    std::error_code ec;
    fs::remove(f, ec);
  }
  std::ofstream(cfg_path) << cfg.dump(2) << "\n";
  const std::string xml_path = (out / (a.name + ".cyclonedds.xml")).string();
  {
    dds::LoopbackOptions net;
    net.tag = tag;
    std::ofstream(xml_path) << dds::loopback_config_xml(net) << "\n";
  }

  std::printf("rig: %s run of %s with %s, %.2f s (%ld ticks), domain %d, tag %s (loopback only)\n",
              mode.c_str(), fs::path(scenario).filename().string().c_str(),
              fs::path(controller).filename().string().c_str(), duration,
              std::lround(duration / period) + 1, a.domain, tag.c_str());
  std::printf("rig: config %s, logs in %s\n", cfg_path.c_str(), logs.string().c_str());
  std::printf("rig: outside tools join with CYCLONEDDS_URI=file://%s (domain %d)\n", xml_path.c_str(),
              a.domain);
  std::fflush(stdout);

  const deploy::StopSignals signals;  // SIGINT/SIGTERM -> stop everything and fail

  const std::vector<std::string> common = {"--config", cfg_path, "--domain",
                                           std::to_string(a.domain), "--tag", tag};
  std::map<std::string, std::unique_ptr<Child>> ch;
  const auto log_of = [&](const std::string& k) { return (logs / (k + ".log")).string(); };
  const auto t_start = Clock::now();
  const auto elapsed = [&] { return std::chrono::duration<double>(Clock::now() - t_start).count(); };

  // Recorder first (it records from tick 0: the plant waits for its heartbeat).
  ch["recorder"] = spawn(
      "recorder", exe["recorder"],
      std::vector<std::string>{"-o", db, "--domain", std::to_string(a.domain), "--tag", tag,
                               "--run-config", cfg_path, "--status-ms", "0", "--overwrite"},
      log_of("recorder"));
  while (!fs::exists(db)) {
    if (auto st = ch["recorder"]->wait(0.02))
      fail("recorder exited with status " + std::to_string(*st) + " before it started recording",
           ch["recorder"].get());
    if (elapsed() > 20) fail("recorder did not create " + db + " within 20 s", ch["recorder"].get());
  }
  std::unique_ptr<Child> dashboard;
  if (a.dashboard) {
    dashboard = start_dashboard_child({"rig", a.domain, tag, cfg.value("partition", "sim"), db,
                                       log_of("dashboard"), a.dashboard_port, {}});
  }
  for (const auto& k : kinds) {
    if (k == "recorder") continue;
    ch[k] = spawn(k, exe[k], common, log_of(k));
  }

  // Wait for the plant; any failure stops everything.
  const auto check_others = [&](bool plant_done) {
    for (auto& [k, c] : ch) {
      if (k == "plant_simulator") continue;
      const auto st = c->wait(0);
      if (!st) continue;
      if (*st != 0)
        fail(k + " exited with status " + std::to_string(*st) + " (log " + c->log_file() + ")", c.get());
      if (!plant_done && k == "recorder")
        fail("recorder exited before the end of the run (log " + c->log_file() + ")", c.get());
    }
  };
  std::unique_ptr<recording::RecordingReader> reader;
  double next_progress = a.progress_s;
  int64_t last_rows = 0;
  double last_t = 0;
  Child& plant_c = *ch["plant_simulator"];
  int plant_status = -1;
  for (;;) {
    if (auto st = plant_c.wait(0.05)) {
      plant_status = *st;
      break;
    }
    if (signals.received()) fail("interrupted; processes stopped", nullptr);
    check_others(false);
    if (elapsed() > a.timeout_s)
      fail("timeout: the run took longer than --timeout " + std::to_string(a.timeout_s) + " s",
           &plant_c);
    if (a.progress_s > 0 && elapsed() >= next_progress) {
      next_progress += a.progress_s;
      int64_t rows = 0;
      try {
        if (!reader) reader = std::make_unique<recording::RecordingReader>(db);
        rows = reader->count("hasel/sim/truth");
      } catch (const std::exception&) {
        reader.reset();
      }
      const double now = elapsed();
      if (rows == 0) {
        std::printf("rig: %6.1f s  waiting for discovery / first tick\n", now);
      } else {
        const double rate = now > last_t ? static_cast<double>(rows - last_rows) / (now - last_t) : 0;
        std::printf("rig: %6.1f s  sim %.2f / %.2f s  (%.0f cycles/s recorded)\n", now,
                    static_cast<double>(rows - 1) * period, duration, rate);
      }
      std::fflush(stdout);
      last_rows = rows;
      last_t = now;
    }
  }
  reader.reset();
  if (plant_status != 0)
    fail("plant_simulator exited with status " + std::to_string(plant_status) + " (log " +
             plant_c.log_file() + ")",
         &plant_c);
  // The peers exit 0 when they see the plant STOPPING.
  for (auto& [k, c] : ch) {
    if (k == "recorder" || k == "plant_simulator") continue;
    const auto st = c->wait(peer_timeout + 5);
    if (!st) fail(k + " did not exit after the plant stopped (log " + c->log_file() + ")", c.get());
    if (*st != 0)
      fail(k + " exited with status " + std::to_string(*st) + " (log " + c->log_file() + ")", c.get());
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(300));  // last samples into the recorder
  Child& rec = *ch["recorder"];
  rec.signal(SIGTERM);
  const auto rst = rec.wait(30);
  if (!rst) fail("recorder did not stop within 30 s of SIGTERM", &rec);
  if (*rst != 0) fail("recorder exited with status " + std::to_string(*rst), &rec);
  const double wall = elapsed();

  // Export, then the metrics from the CSV.
  recording::ExportResult r = recording::export_experiment(db);
  r.experiment.meta["scenario"] = scenario;
  r.experiment.meta["controller_file"] = controller;
  r.experiment.meta["rig_config"] = cfg_path;
  io::write_experiment(r.experiment, csv);
  const json ps = summary_of(plant_c.log_file());
  std::printf("rig: done in %.1f s wall", wall);
  if (ps.is_object() && ps.contains("cycles_per_s"))
    std::printf("; plant: %s ticks, %.0f cycles/s", ps.value("ticks", json()).dump().c_str(),
                ps["cycles_per_s"].get<double>());
  std::printf("\n");
  std::printf("rig: recording %s\nrig: exported %s: %zu rows of actuator %u (v_V from %s)\n",
              db.c_str(), csv.c_str(), r.experiment.rows(), r.actuator, r.v_source.c_str());
  if (r.experiment.meta.contains("recorded_lost_samples"))
    std::printf("rig: samples lost in the recording: %s\n",
                r.experiment.meta["recorded_lost_samples"].dump().c_str());
  const auto expected = static_cast<std::size_t>(std::llround(duration / period)) + 1;
  if (mode == "lockstep" && r.experiment.rows() != expected)
    std::printf("rig: warning: %zu exported rows, %zu ticks expected\n", r.experiment.rows(),
                expected);
  std::fflush(stdout);
  print_csv_metrics(csv, scenario);
}

}  // namespace

void register_rig(CLI::App& app) {
  auto a = std::make_shared<RigArgs>();
  auto* sub = app.add_subcommand(
      "rig",
      "run the distributed rig (recorder + 5 services) on a loopback DDS domain, export the "
      "recording and print its tracking metrics");
  sub->option_defaults()->multi_option_policy(CLI::MultiOptionPolicy::TakeLast);  // run.sh defaults, then "$@"
  sub->add_option("--config,-c", a->config, "rig configuration (deploy/services/*.json)")->capture_default_str()
      ->check(CLI::ExistingFile);
  sub->add_option("--scenario", a->scenario, "scenario file (overrides the config's)")
      ->check(CLI::ExistingFile);
  sub->add_option("--controller", a->controller, "controller file (overrides the config's)")
      ->check(CLI::ExistingFile);
  sub->add_option("--duration", a->duration_s, "run only the first D seconds of the scenario");
  sub->add_option("--domain", a->domain, "DDS domain id")->capture_default_str()->check(CLI::Range(0, 232));
  sub->add_option("--tag", a->tag, "discovery tag [A-Za-z0-9_.-] (default rig-<pid>)");
  sub->add_option("--out-dir,-o", a->out_dir, "folder for the recording, CSV and logs")->capture_default_str();
  sub->add_option("--name", a->name, "base name of the output files")->capture_default_str();
  sub->add_option("--bin-dir", a->bin_dir,
                  "folder of the service executables (default: <prefix>/libexec/hasel-rig, or <build>/services, beside hasel)");
  sub->add_option("--seed", a->seed, "plant noise seed (overrides the config's)");
  sub->add_option("--timeout", a->timeout_s, "fail if the run takes longer [s]")->capture_default_str();
  sub->add_option("--progress", a->progress_s, "progress line period [s], 0 = none")->capture_default_str();
  sub->add_flag("--dashboard", a->dashboard, "also serve the live dashboard (hasel dashboard) during the run");
  sub->add_option("--dashboard-port", a->dashboard_port, "its port on 127.0.0.1 (0 = any free one)")
      ->capture_default_str()->check(CLI::Range(0, 65535));
  sub->callback([a] { run_rig(*a); });
}

}  // namespace hasel::cli
