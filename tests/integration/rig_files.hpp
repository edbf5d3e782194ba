// Shared by the multi-process integration tests: where the service executables are (compile
// definitions HASEL_<SERVICE>_EXE of each test target), and a real-time rig that ramps to a
// plateau and holds it (deploy/services/rig_realtime.json with a scenario of its own).
#pragma once

#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "hasel/deploy/process.hpp"

namespace rig_test {

/// The five loop services, in the order they are started.
inline const std::vector<std::string> kLoopServices = {"reference_generator", "sensor_acquisition",
                                                       "controller", "amplifier_output",
                                                       "plant_simulator"};

/// The executable of a loop service or of the recorder.
inline const std::map<std::string, std::string>& service_executables() {
  static const std::map<std::string, std::string> exe = {
      {"reference_generator", HASEL_REFERENCE_GENERATOR_EXE},
      {"sensor_acquisition", HASEL_SENSOR_ACQUISITION_EXE},
      {"controller", HASEL_CONTROLLER_EXE},
      {"amplifier_output", HASEL_AMPLIFIER_OUTPUT_EXE},
      {"plant_simulator", HASEL_PLANT_SIMULATOR_EXE},
      {"recorder", HASEL_RECORDER_EXE}};
  return exe;
}

/// Writes dir/scenario.json (Fig. 8's settings, a 0.8 s ramp to plateau_m, then a 60 s hold)
/// and dir/rig.json (rig_realtime.json with it, the plant running duration_s once every
/// participant of wait_for is RUNNING); returns the configuration's path.
inline std::string write_plateau_rig(const std::filesystem::path& dir, double plateau_m,
                                     double duration_s, const std::vector<std::string>& wait_for) {
  using nlohmann::json;
  namespace fs = std::filesystem;
  const std::string src = HASEL_SOURCE_DIR;
  const std::string sdir = src + "/deploy/services/";
  json cfg = json::parse(hasel::deploy::read_file(sdir + "rig_realtime.json"));
  json scen = json::parse(hasel::deploy::read_file(src + "/deploy/scenarios/fig8_ramps.json"));
  scen["reference"] = json::array({{{"type", "ramp"}, {"to_m", plateau_m}, {"duration_s", 0.8}},
                                   {{"type", "hold"}, {"duration_s", 60.0}}});
  scen.erase("controllers");
  std::ofstream(dir / "scenario.json") << scen.dump(2);
  cfg["scenario"] = (dir / "scenario.json").string();
  cfg["controller_file"] =
      fs::absolute(sdir + cfg["controller_file"].get<std::string>()).lexically_normal().string();
  cfg["plant_simulator"]["duration_s"] = duration_s;
  cfg["plant_simulator"]["wait_for"] = wait_for;
  const std::string path = (dir / "rig.json").string();
  std::ofstream(path) << cfg.dump(2);
  return path;
}

/// Calls drain() every 2 ms until pred() holds or timeout_s passes; pred() after a last drain.
inline bool drain_until(const std::function<void()>& drain, const std::function<bool()>& pred,
                        double timeout_s) {
  const auto end = std::chrono::steady_clock::now() + std::chrono::duration<double>(timeout_s);
  while (std::chrono::steady_clock::now() < end) {
    drain();
    if (pred()) return true;
    usleep(2000);
  }
  drain();
  return pred();
}

/// The first max_chars of each child's log, headed "---- <name>" (for failure messages).
template <typename Children, typename LogPath>
std::string head_of_logs(const Children& children, LogPath log_path, std::size_t max_chars) {
  std::string s;
  for (const auto& [name, child] : children)
    s += "---- " + name + "\n" + hasel::deploy::read_file(log_path(name)).substr(0, max_chars) +
         "\n";
  return s;
}

}  // namespace rig_test
