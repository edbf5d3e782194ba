// Sub-commands of the `hasel` command-line tool. Each registers itself on the CLI11 app and
// runs when selected; errors are thrown and reported by main().
#pragma once

#include <CLI/CLI.hpp>
#include <map>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>

#include "hasel/control/metrics.hpp"
#include "hasel/deploy/health.hpp"
#include "hasel/deploy/process.hpp"

namespace hasel::cli {

/// A run (rig, launch) that completed but failed its health verdict: main() prints it and exits
/// with hasel::deploy::kUnhealthyExit (4).
class UnhealthyRun : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

void register_simulate(CLI::App& app);
void register_open_loop_demo(CLI::App& app);
void register_experiment(CLI::App& app);
void register_tune(CLI::App& app);
void register_identify(CLI::App& app);
void register_diagnose(CLI::App& app);
void register_export(CLI::App& app);
void register_metrics(CLI::App& app);
void register_rig(CLI::App& app);
void register_launch(CLI::App& app);     // cmd_launch.cpp: deployments on this machine
void register_compose(CLI::App& app);    // cmd_compose.cpp: their docker-compose files
void register_container(CLI::App& app);  // cmd_container.cpp: services in one process
// Looking at a running rig (read-only DDS participants) and replaying recordings.
void register_dashboard(CLI::App& app);  // cmd_dashboard.cpp
void register_foxglove(CLI::App& app);   // cmd_dashboard.cpp
void register_observe(CLI::App& app);    // cmd_observe.cpp: topics, echo, hz
void register_replay(CLI::App& app);     // cmd_replay.cpp
// cmd_dashboard.cpp: `hasel dashboard` as a child of `hasel rig/launch --dashboard`; returns
// once it serves, after printing "<who>: dashboard <url>". Stopped when the pointer goes.
struct DashboardChild {
  std::string who;  // prefix of the printed line ("rig", "launch")
  int domain = 42;
  std::string tag, partition, recording, log_file;
  int port = 8642;
  std::map<std::string, std::string> env;  // e.g. CYCLONEDDS_URI of a deployment
  bool estop = false;  // the e-stop button (hasel dashboard --estop): identity operator's env
};
std::unique_ptr<deploy::ChildProcess> start_dashboard_child(const DashboardChild& c);
// --security DIR of the observing tools (dashboard, foxglove, topics, echo, hz): they join a
// secured domain as identity `observer` (read-only), the dashboard with --estop as `operator`
// (`identities` says which, in the help text; cmd_dashboard.cpp).
void add_security_option(
    CLI::App* sub, std::string& dir,
    const std::string& identities = "identity observer (reads every topic, may write none)");
void register_plot(CLI::App& app);      // cmd_plot.cpp: figures
void register_security(CLI::App& app);  // cmd_security.cpp: hasel security init DIR
void register_estop(CLI::App& app);     // cmd_estop.cpp: the operator's e-stop
// cmd_metrics.cpp (also used by `hasel rig`): prints the metrics table of an experiment CSV
// and returns it.
control::Metrics print_csv_metrics(const std::string& csv_path, const std::string& scenario_path);
// cmd_plot.cpp (also used by rig, experiment): figures of recordings, CSVs and folders (see
// there); returns the PNGs written.
std::vector<std::string> plot_inputs(const std::vector<std::string>& inputs,
                                     const std::string& out_dir = {},
                                     const std::string& scenario = {});

}  // namespace hasel::cli
