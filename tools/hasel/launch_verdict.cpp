// hasel launch's verdict on a finished run (launch_verdict.hpp).
#include "launch_verdict.hpp"

#include <algorithm>
#include <fstream>
#include <nlohmann/json.hpp>
#include <set>
#include <string>

#include "hasel/deploy/process.hpp"
#include "run_health.hpp"

namespace hasel::cli {
namespace {

namespace fs = std::filesystem;

/// The scenario of a plan's reference generator (its config's "scenario", relative to the
/// config file; the process runs in the plan's root): "" when the plan has none.
std::string scenario_of(const deploy::Plan& plan) {
  for (const auto& p : plan.processes) {
    std::string config = p.program == "reference_generator" ? p.config : "";
    for (std::size_t i = 0; i < p.component_programs.size(); ++i)
      if (p.component_programs[i] == "reference_generator") config = p.component_configs[i];
    if (config.empty()) continue;
    const fs::path cfg =
        fs::path(config).is_absolute() ? fs::path(config) : fs::path(plan.root) / config;
    std::ifstream in(cfg);
    if (!in) return {};
    const nlohmann::json j = nlohmann::json::parse(in, nullptr, false);
    if (!j.is_object() || !j.contains("scenario") || !j["scenario"].is_string()) return {};
    const fs::path sc(j["scenario"].get<std::string>());
    return (sc.is_absolute() ? sc : cfg.parent_path() / sc).lexically_normal().string();
  }
  return {};
}

}  // namespace

/// The run's health verdict (hasel/deploy/health.hpp) against the deployment's `health`: the
/// summary of every service process in its log, and of the recording a recorder wrote (its
/// -o) the losses of each topic (every topic the plan's services write must have rows) and,
/// where the scenario has a reference, the tracking error (run_health.hpp).
deploy::Verdict judge_launch(const deploy::Plan& plan, const fs::path& run_abs) {
  static const std::set<std::string> kServices = {"reference_generator", "sensor_acquisition",
                                                  "controller", "amplifier_output",
                                                  "plant_simulator"};
  deploy::Verdict v;
  std::set<std::string> expected;
  bool reference = false;
  for (const auto& p : plan.processes) {
    if (!p.components.empty()) {  // a container: its components' summaries in its one log
      const std::string log = (run_abs / "logs" / (p.name + ".log")).string();
      for (std::size_t i = 0; i < p.components.size(); ++i) {
        v.add_summary(p.components[i], deploy::summary_in_log(log, p.component_programs[i]),
                      plan.health);
        for (const auto& t : topics_written_by(p.component_programs[i])) expected.insert(t);
        reference = reference || p.component_programs[i] == "reference_generator";
      }
      continue;
    }
    if (!kServices.count(p.program)) continue;
    v.add_summary(p.name, deploy::summary_in_log((run_abs / "logs" / (p.name + ".log")).string()),
                  plan.health);
    for (const auto& t : topics_written_by(p.program)) expected.insert(t);
    reference = reference || p.program == "reference_generator";
  }
  const std::string scenario = scenario_of(plan);
  for (const auto& p : plan.processes) {
    if (p.program != "recorder") continue;
    const auto o = std::find_if(p.args.begin(), p.args.end(),
                                [](const std::string& x) { return x == "-o" || x == "--output"; });
    if (o == p.args.end() || o + 1 == p.args.end()) continue;
    RecordingScope sc;
    sc.db = (fs::path(*(o + 1)).is_absolute() ? fs::path(*(o + 1)) : fs::path(plan.root) / *(o + 1))
                .string();
    if (!plan.partition.empty()) sc.partition = plan.partition;
    sc.scenario = scenario;
    sc.reference = reference;
    sc.expected_topics.assign(expected.begin(), expected.end());
    judge_recording(v, sc, plan.health, p.name);
  }
  return v;
}

}  // namespace hasel::cli
