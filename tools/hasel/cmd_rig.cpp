// hasel rig: the main job of the distributed rig. Starts the recorder and the services
// (reference_generator, sensor_acquisition, controller, amplifier_output and, when the
// configuration has one, plant_simulator) as child processes on one loopback DDS domain with a
// discovery tag, runs the scenario of the rig configuration (default
// deploy/services/rig_lockstep.json: Fig. 8 ramps, IDA-PBC + IA, in lockstep), waits until the
// plant ends (or, on hardware, until the scenario's duration has passed), stops the recorder,
// exports the recording to the experiment CSV (+ .meta.json), prints the tracking metrics
// computed from that CSV and draws its figure.
//
// Every run gets its own folder, never reused: <out-dir>/<name>-YYYYMMDD-HHMMSS/ (and
// <out-dir>/latest -> it), or exactly --run-dir (where existing outputs are an error unless
// --overwrite):
//   <name>.db            the recording (SQLite, services/recorder/README.md; it stores the
//                        rig configuration and the scenario, controller and model files)
//   <name>.csv           its export (+ .meta.json with "scenario", "controller_file")
//   <name>.png / .svg    the figure (`hasel plot`; --no-plot: none)
//   <name>.rig.json      the rig configuration the services ran with
//   logs/*.log           one log per process
//
// The configuration is honoured, or refused naming why: the recorder listens on its
// "partition"; the device backends of sensor_acquisition / amplifier_output / plant_simulator
// ("sim" or "iio") are the services' own; with an "iio" device and a plant simulator the fake
// sysfs tree is /dev/shm/hasel-iio-<tag> (HASEL_IIO_ROOT), removed after the run; without a
// plant_simulator section the rig is hardware: the IIO devices must exist under iio.root.
//   <name>.cyclonedds.xml  the Cyclone configuration (loopback, the run's tag) an outside
//                        tool needs to join: CYCLONEDDS_URI=file://<it>
// --dashboard also starts `hasel dashboard` on the run's domain and tag (cmd_dashboard.cpp).
// Processes are started and stopped with the helpers of `hasel launch` (hasel/deploy/process.hpp).
//
// The plant waits for the recorder's RUNNING heartbeat (it is added to plant_simulator.wait_for)
// so the recording starts at tick 0. Any process exiting with a non-zero status (or the
// recorder exiting early, or the overall timeout) stops the others and fails the command with
// the process, its status and the tail of its log. No DDS in this process: only processes.
// Processes are started and stopped with the helpers of `hasel launch` (hasel/deploy/process.hpp).
#include <signal.h>
#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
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
#include "hasel/dds/security.hpp"
#include "hasel/deploy/data_dir.hpp"
#include "hasel/deploy/health.hpp"
#include "hasel/deploy/process.hpp"
#include "hasel/io/experiment_csv.hpp"
#include "hasel/recording/export.hpp"
#include "hasel/recording/reader.hpp"
#include "hasel/service/option_checks.hpp"
#include "run_dir.hpp"
#include "run_health.hpp"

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
  std::string run_dir;
  bool overwrite = false;
  bool no_plot = false;
  std::string name = "rig_fig8";
  std::string bin_dir;
  int64_t seed = -1;
  double timeout_s = 900;
  double progress_s = 2;
  bool dashboard = false;
  bool dashboard_estop = false;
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
                             const std::vector<std::string>& args, const std::string& log,
                             const std::map<std::string, std::string>& env = {}) {
  deploy::ProcessSpec spec;
  spec.name = name;
  spec.exe = exe;
  spec.args = args;
  spec.log_file = log;
  spec.env = env;
  return std::make_unique<Child>(spec);
}

std::string abs_from(const fs::path& base, const std::string& p) {
  return fs::absolute(fs::path(p).is_absolute() ? fs::path(p) : base / p)
      .lexically_normal()
      .string();
}

[[noreturn]] void fail(const std::string& what, const Child* c) {
  if (c) {
    std::fprintf(stderr, "---- last lines of %s ----\n%s----\n", c->log_file().c_str(),
                 tail_of(c->log_file(), 15).c_str());
  }
  throw std::runtime_error(what);
}

// The device backend a service section names ("sim" when absent); anything else is refused.
std::string device_of(const json& cfg, const std::string& section, const std::string& file) {
  if (!cfg.contains(section) || !cfg[section].is_object()) return "sim";
  const json& s = cfg[section];
  if (!s.contains("device")) return "sim";
  if (!s["device"].is_string())
    throw std::runtime_error(file + ": key '" + section + ".device': expected \"sim\" or \"iio\"");
  const std::string d = s["device"];
  if (d != "sim" && d != "iio")
    throw std::runtime_error(file + ": key '" + section + ".device': '" + d +
                             "' is not a device hasel rig can run (sim, iio)");
  return d;
}

// Removes the run's temporary IIO tree however the run ends.
struct IioTree {
  std::string root;
  ~IioTree() {
    if (!root.empty()) remove_iio_tree(root);
  }
};

void run_rig(const RigArgs& a) {
  // Configuration: every path absolute so the file can live anywhere.
  const fs::path cfg_dir = fs::absolute(a.config).parent_path();
  json cfg = json::parse(slurp(a.config), nullptr, false);
  if (cfg.is_discarded() || !cfg.is_object())
    throw std::runtime_error(a.config + ": not a JSON object (or missing)");
  for (const char* k : {"scenario", "controller_file", "model"}) {
    if (cfg.contains(k) && cfg[k].is_string())
      cfg[k] = abs_from(cfg_dir, cfg[k].get<std::string>());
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

  // What the configuration runs on.
  const bool has_plant = cfg.contains("plant_simulator") && cfg["plant_simulator"].is_object();
  const std::string sensor_dev = device_of(cfg, "sensor_acquisition", a.config);
  const std::string amp_dev = device_of(cfg, "amplifier_output", a.config);
  const std::string plant_dev = has_plant ? device_of(cfg, "plant_simulator", a.config) : "";
  if (has_plant && (sensor_dev == "iio" || amp_dev == "iio") && plant_dev != "iio")
    throw std::runtime_error(a.config +
                             ": sensor_acquisition / amplifier_output use device iio but "
                             "plant_simulator.device is '" +
                             plant_dev +
                             "': the plant must emulate the IIO converters (device iio)");
  if (has_plant && plant_dev == "iio" && (sensor_dev != "iio" || amp_dev != "iio"))
    throw std::runtime_error(
        a.config + ": plant_simulator.device is iio but sensor_acquisition is '" + sensor_dev +
        "' and amplifier_output is '" + amp_dev + "' (both must be iio)");
  if (!has_plant && (sensor_dev != "iio" || amp_dev != "iio"))
    throw std::runtime_error(a.config + ": no plant_simulator section and sensor_acquisition '" +
                             sensor_dev + "' / amplifier_output '" + amp_dev +
                             "': without a plant the devices must be real (device iio)");
  const bool hardware = !has_plant;
  // DDS Security: each process gets only its own identity's folder, DIR/<program> (the
  // dashboard DIR/observer), as `hasel launch` does, not every key through this environment.
  std::string security_dir;
  if (const char* sec = std::getenv(dds::kSecurityDirEnv); sec != nullptr && *sec != '\0') {
    security_dir = fs::absolute(sec).lexically_normal().string();
    if (!fs::exists(fs::path(security_dir) / "governance.p7s"))
      throw std::runtime_error(std::string(dds::kSecurityDirEnv) + "=" + sec +
                               ": no governance.p7s there (`hasel security init " + sec +
                               "` creates the material)");
    unsetenv(dds::kSecurityDirEnv);
  }
  const auto identity_env = [&](const std::string& identity) {
    std::map<std::string, std::string> env;
    if (!security_dir.empty())
      env[dds::kSecurityIdentityDirEnv] = (fs::path(security_dir) / identity).string();
    return env;
  };
  if (hardware) {
    if (security_dir.empty())
      std::printf(
          "rig: warning: %s drives real devices without DDS Security (HASEL_SECURITY_DIR is "
          "not set): any participant on the domain could command the amplifier; `hasel "
          "security init DIR` and HASEL_SECURITY_DIR=DIR secure it (docs/safety.md)\n",
          a.config.c_str());
  }
  const std::string partition = cfg.value("partition", std::string("sim"));
  IioTree iio_tree;
  std::map<std::string, std::string> child_env;
  if (hardware) {
    std::string root = cfg.contains("iio")
                           ? cfg["iio"].value("root", std::string("/sys/bus/iio/devices"))
                           : std::string("/sys/bus/iio/devices");
    if (const char* env = std::getenv("HASEL_IIO_ROOT"); env && *env) root = env;
    for (const char* conv : {"adc", "dac"}) {
      std::string dev;
      if (cfg.contains("iio") && cfg["iio"].contains(conv) && cfg["iio"][conv].is_object())
        dev = cfg["iio"][conv].value("device", std::string());
      if (dev.empty())
        throw std::runtime_error(a.config + ": key 'iio." + std::string(conv) + ".device' missing");
      if (!fs::exists(fs::path(root) / dev))
        throw std::runtime_error(
            a.config + ": the rig runs on hardware (no plant_simulator section), but the " +
            std::string(conv == std::string("adc") ? "ADC" : "DAC") + " " +
            (fs::path(root) / dev).string() +
            " does not exist (iio.root / HASEL_IIO_ROOT): no such device on this "
            "machine; deploy/services/rig_emulated.json runs the IIO path without hardware");
    }
  } else if (plant_dev == "iio") {
    iio_tree.root = "/dev/shm/hasel-iio-" + tag;
    child_env["HASEL_IIO_ROOT"] = iio_tree.root;
  }

  json dummy = json::object();
  json& plant = has_plant ? cfg["plant_simulator"] : dummy;
  if (has_plant) {
    if (a.duration_s > 0) plant["duration_s"] = a.duration_s;
    if (a.seed >= 0) plant["seed"] = a.seed;
    json wait_for = plant.value("wait_for", json::array());
    wait_for.push_back("recorder");
    plant["wait_for"] = wait_for;
  }
  const std::string scenario = cfg.value("scenario", "");
  const std::string controller = cfg.value("controller_file", "");
  const std::string mode = cfg.value("mode", "lockstep");
  if (hardware && mode != "realtime")
    throw std::runtime_error(a.config + ": key 'mode': '" + mode +
                             "' needs a plant simulator (hardware runs realtime)");
  double duration = has_plant ? plant.value("duration_s", 0.0) : a.duration_s;
  if (duration <= 0 && !scenario.empty()) {
    const json sj = json::parse(slurp(scenario), nullptr, false);
    if (sj.is_object() && sj.contains("duration_s")) duration = sj["duration_s"].get<double>();
    if (duration <= 0 && sj.is_object() && sj.contains("reference")) {
      for (const auto& s : sj["reference"]) duration += s.value("duration_s", 0.0);
    }
  }
  if (hardware && !(duration > 0))
    throw std::runtime_error(
        a.config + ": hardware run without a duration (give --duration or a scenario with one)");
  deploy::HealthThresholds health;
  try {
    health = deploy::health_of(cfg);
  } catch (const deploy::HealthConfigError& e) {
    throw std::runtime_error(a.config + ": " + e.what());
  }
  const double period = cfg.value("period_s", 1e-3);
  const double peer_timeout = cfg.value("peer_timeout_s", 5.0);

  // Executables.
  const std::string bin = a.bin_dir.empty() ? deploy::services_dir_beside_self() : a.bin_dir;
  std::vector<std::string> kinds = {"recorder", "reference_generator", "sensor_acquisition",
                                    "controller", "amplifier_output"};
  if (has_plant) kinds.push_back("plant_simulator");
  std::map<std::string, std::string> exe;
  for (const auto& k : kinds) {
    exe[k] = deploy::find_executable(k, bin, /*search_path=*/false);
    if (exe[k].empty())
      throw std::runtime_error(k + ": executable not found under " + bin +
                               " (build the services, or pass --bin-dir)");
  }

  // Output files: a new run folder, or exactly --run-dir.
  fs::path out;
  if (a.run_dir.empty()) {
    out = new_run_dir(a.out_dir, a.name);
  } else {
    out = fs::absolute(a.run_dir).lexically_normal();
    fs::create_directories(out);
  }
  const std::string db = (out / (a.name + ".db")).string();
  const std::string csv = (out / (a.name + ".csv")).string();
  const std::string cfg_path = (out / (a.name + ".rig.json")).string();
  const fs::path logs = out / "logs";
  const std::vector<std::string> outputs = {db,
                                            db + "-wal",
                                            db + "-shm",
                                            csv,
                                            io::meta_path_for(csv),
                                            cfg_path,
                                            (out / (a.name + ".png")).string(),
                                            (out / (a.name + ".svg")).string()};
  for (const std::string& f : outputs) {
    if (!fs::exists(f)) continue;
    if (!a.overwrite)
      throw std::runtime_error(f +
                               ": exists (a recording is never replaced without --overwrite; "
                               "without --run-dir every run gets a new folder)");
    fs::remove(f);
  }
  fs::create_directories(logs);
  std::ofstream(cfg_path) << cfg.dump(2) << "\n";
  const std::string xml_path = (out / (a.name + ".cyclonedds.xml")).string();
  {
    dds::LoopbackOptions net;
    net.tag = tag;
    std::ofstream(xml_path) << dds::loopback_config_xml(net) << "\n";
  }

  std::printf(
      "rig: %s run of %s with %s, %.2f s (%ld ticks), domain %d, tag %s, partition %s, "
      "devices %s/%s%s (loopback only)\n",
      mode.c_str(), fs::path(scenario).filename().string().c_str(),
      fs::path(controller).filename().string().c_str(), duration,
      std::lround(duration / period) + 1, a.domain, tag.c_str(), partition.c_str(),
      sensor_dev.c_str(), amp_dev.c_str(),
      hardware ? ", hardware (no plant simulator)" : (", plant simulator " + plant_dev).c_str());
  std::printf("rig: run folder %s\n", out.string().c_str());
  std::printf("rig: outside tools join with CYCLONEDDS_URI=file://%s (domain %d)\n",
              xml_path.c_str(), a.domain);
  std::fflush(stdout);

  const deploy::StopSignals signals;  // SIGINT/SIGTERM -> stop everything and fail

  const std::vector<std::string> common = {
      "--config", cfg_path, "--domain", std::to_string(a.domain), "--tag", tag};
  std::map<std::string, std::unique_ptr<Child>> ch;
  const auto log_of = [&](const std::string& k) { return (logs / (k + ".log")).string(); };
  const auto t_start = Clock::now();
  const auto elapsed = [&] {
    return std::chrono::duration<double>(Clock::now() - t_start).count();
  };

  // Recorder first (it records from tick 0: the plant waits for its heartbeat). It stores the
  // run configuration and the files it names (scenario, controller, model).
  ch["recorder"] = spawn("recorder", exe["recorder"],
                         std::vector<std::string>{"-o", db, "--domain", std::to_string(a.domain),
                                                  "--tag", tag, "--partition", partition,
                                                  "--run-config", cfg_path, "--status-ms", "0"},
                         log_of("recorder"), identity_env("recorder"));
  while (!fs::exists(db)) {
    if (auto st = ch["recorder"]->wait(0.02))
      fail("recorder exited with status " + std::to_string(*st) + " before it started recording",
           ch["recorder"].get());
    if (elapsed() > 20)
      fail("recorder did not create " + db + " within 20 s", ch["recorder"].get());
  }
  std::unique_ptr<Child> dashboard;
  if (a.dashboard || a.dashboard_estop) {
    dashboard = start_dashboard_child({"rig", a.domain, tag, cfg.value("partition", "sim"), db,
                                       log_of("dashboard"), a.dashboard_port,
                                       identity_env(a.dashboard_estop ? "operator" : "observer"),
                                       a.dashboard_estop});
  }
  for (const auto& k : kinds) {
    if (k == "recorder") continue;
    auto env = child_env;
    for (const auto& [key, value] : identity_env(k)) env[key] = value;
    ch[k] = spawn(k, exe[k], common, log_of(k), env);
  }

  // Wait for the plant (or the duration, on hardware); any failure stops everything.
  const std::string ender = has_plant ? "plant_simulator" : "";
  const auto check_others = [&](bool done) {
    for (auto& [k, c] : ch) {
      if (k == ender) continue;
      const auto st = c->wait(0);
      if (!st) continue;
      if (*st != 0)
        fail(k + " exited with status " + std::to_string(*st) + " (log " + c->log_file() + ")",
             c.get());
      if (!done && (k == "recorder" || hardware))
        fail(k + " exited before the end of the run (log " + c->log_file() + ")", c.get());
    }
  };
  std::unique_ptr<recording::RecordingReader> reader;
  double next_progress = a.progress_s;
  int64_t last_rows = 0;
  double last_t = 0;
  const std::string progress_topic = hardware ? "hasel/eng/measurement" : "hasel/sim/truth";
  Child* plant_c = has_plant ? ch["plant_simulator"].get() : nullptr;
  int plant_status = -1;
  const double hw_end_s = duration + cfg.value("startup_timeout_s", 5.0);
  for (;;) {
    if (plant_c) {
      if (auto st = plant_c->wait(0.05)) {
        plant_status = *st;
        break;
      }
    } else {
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
      if (elapsed() >= hw_end_s) break;
    }
    if (signals.received()) fail("interrupted; processes stopped", nullptr);
    check_others(false);
    if (elapsed() > a.timeout_s)
      fail("timeout: the run took longer than --timeout " + std::to_string(a.timeout_s) + " s",
           plant_c);
    if (a.progress_s > 0 && elapsed() >= next_progress) {
      next_progress += a.progress_s;
      int64_t rows = 0;
      try {
        if (!reader) reader = std::make_unique<recording::RecordingReader>(db);
        rows = reader->count(progress_topic);
      } catch (const std::exception&) {
        reader.reset();
      }
      const double now = elapsed();
      if (rows == 0) {
        std::printf("rig: %6.1f s  waiting for discovery / first tick\n", now);
      } else {
        const double rate =
            now > last_t ? static_cast<double>(rows - last_rows) / (now - last_t) : 0;
        std::printf("rig: %6.1f s  %s %.2f / %.2f s  (%.0f cycles/s recorded)\n", now,
                    hardware ? "measured" : "sim", static_cast<double>(rows - 1) * period, duration,
                    rate);
      }
      std::fflush(stdout);
      last_rows = rows;
      last_t = now;
    }
  }
  reader.reset();
  if (plant_c && plant_status != 0)
    fail("plant_simulator exited with status " + std::to_string(plant_status) + " (log " +
             plant_c->log_file() + ")",
         plant_c);
  // Simulated: the peers exit 0 when they see the plant STOPPING. Hardware: they are stopped.
  for (auto& [k, c] : ch) {
    if (k == "recorder" || k == ender) continue;
    if (hardware) c->signal(SIGINT);
  }
  for (auto& [k, c] : ch) {
    if (k == "recorder" || k == ender) continue;
    const auto st = c->wait(peer_timeout + 5);
    if (!st)
      fail(k + " did not exit after the " +
               std::string(hardware ? "end of the run" : "plant stopped") + " (log " +
               c->log_file() + ")",
           c.get());
    if (*st != 0 && !(hardware && *st == 128 + SIGINT))
      fail(k + " exited with status " + std::to_string(*st) + " (log " + c->log_file() + ")",
           c.get());
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(300));  // last samples into the recorder
  Child& rec = *ch["recorder"];
  rec.signal(SIGTERM);
  const auto rst = rec.wait(30);
  if (!rst) fail("recorder did not stop within 30 s of SIGTERM", &rec);
  if (*rst != 0) fail("recorder exited with status " + std::to_string(*rst), &rec);
  const double wall = elapsed();

  // Export, then the metrics from the CSV, then the figure.
  recording::ExportResult r = recording::export_experiment(db);
  r.experiment.meta["scenario"] = scenario;
  r.experiment.meta["controller_file"] = controller;
  r.experiment.meta["rig_config"] = cfg_path;
  io::write_experiment(r.experiment, csv);
  std::printf("rig: done in %.1f s wall", wall);
  if (plant_c) {
    const json ps = summary_of(plant_c->log_file());
    if (ps.is_object() && ps.contains("cycles_per_s"))
      std::printf("; plant: %s ticks, %.0f cycles/s", ps.value("ticks", json()).dump().c_str(),
                  ps["cycles_per_s"].get<double>());
  }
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
  (void)print_csv_metrics(csv, scenario);  // the table; the verdict judges the recording
  if (!a.no_plot) plot_inputs({csv});

  // The run's health verdict: every service summary; the recording's losses per topic (every
  // topic the services write must have rows) and, where the scenario has a reference, the
  // tracking (run_health.hpp).
  deploy::Verdict verdict;
  RecordingScope scope;
  scope.db = db;
  scope.partition = partition;
  scope.scenario = scenario;
  for (const auto& k : kinds) {
    if (k == "recorder") continue;
    verdict.add_summary(k, summary_of(ch[k]->log_file()), health);
    for (const auto& t : topics_written_by(k)) scope.expected_topics.push_back(t);
  }
  judge_recording(verdict, scope, health);
  for (const auto& line : verdict.lines("rig")) std::printf("%s\n", line.c_str());
  std::fflush(stdout);
  if (!verdict.pass()) {
    if (!health.enforce) {
      std::printf("rig: health.enforce is false: exit status 0 regardless\n");
    } else {
      std::fflush(stdout);
      throw UnhealthyRun(
          "rig: the run's health verdict failed (thresholds: the 'health' section of " + a.config +
          "; the figures above)");
    }
  }
}

}  // namespace

void register_rig(CLI::App& app) {
  auto a = std::make_shared<RigArgs>();
  auto* sub = app.add_subcommand(
      "rig",
      "run the distributed rig (recorder + services) on a loopback DDS domain, export the "
      "recording, print its tracking metrics and draw its figure");
  sub->option_defaults()->multi_option_policy(
      CLI::MultiOptionPolicy::TakeLast);  // run.sh defaults, then "$@"
  sub->add_option("--config,-c", a->config, "rig configuration (deploy/services/*.json)")
      ->capture_default_str()
      ->check(CLI::ExistingFile);
  sub->add_option("--scenario", a->scenario, "scenario file (overrides the config's)")
      ->check(CLI::ExistingFile);
  sub->add_option("--controller", a->controller, "controller file (overrides the config's)")
      ->check(CLI::ExistingFile);
  sub->add_option("--duration", a->duration_s, "run only the first D seconds of the scenario")
      ->check(checks::kPositive);
  sub->add_option("--domain", a->domain, "DDS domain id")
      ->capture_default_str()
      ->check(CLI::Range(0, 232));
  sub->add_option("--tag", a->tag, "discovery tag [A-Za-z0-9_.-] (default rig-<pid>)");
  sub->add_option("--out-dir,-o", a->out_dir,
                  "results folder: each run in a new <name>-YYYYMMDD-HHMMSS folder in it, latest "
                  "-> the newest")
      ->capture_default_str();
  sub->add_option("--name", a->name,
                  "name of the run (folder <out-dir>/<name>-YYYYMMDD-HHMMSS) and of its files")
      ->capture_default_str();
  sub->add_option("--run-dir", a->run_dir, "write into exactly this folder instead of a new one");
  sub->add_flag("--overwrite", a->overwrite, "replace existing outputs in --run-dir");
  sub->add_flag("--no-plot", a->no_plot, "do not draw the figure");
  sub->add_option("--bin-dir", a->bin_dir,
                  "folder of the service executables (default: <prefix>/libexec/hasel-rig, or "
                  "<build>/services, beside hasel)");
  sub->add_option("--seed", a->seed, "plant noise seed (overrides the config's)")
      ->check(CLI::NonNegativeNumber);
  sub->add_option("--timeout", a->timeout_s, "fail if the run takes longer [s]")
      ->capture_default_str()
      ->check(checks::kPositive);
  sub->add_option("--progress", a->progress_s, "progress line period [s], 0 = none")
      ->capture_default_str()
      ->check(checks::kNonNegative);
  sub->add_flag("--dashboard", a->dashboard,
                "also serve the live dashboard (hasel dashboard) during the run");
  sub->add_flag("--dashboard-estop", a->dashboard_estop,
                "the dashboard with its e-stop button (hasel dashboard --estop; implies "
                "--dashboard)");
  sub->add_option("--dashboard-port", a->dashboard_port, "its port on 127.0.0.1 (0 = any free one)")
      ->capture_default_str()
      ->check(CLI::Range(0, 65535));
  sub->callback([a] { run_rig(*a); });
}

}  // namespace hasel::cli
