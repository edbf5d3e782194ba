// hasel: offline command-line tool (simulate, ...). See docs/deployment.md "Installing".
//
// Exit status: 0 success (also --help, --version); 1 the command failed (bad file, failed
// run, ...; the error is printed); 2 usage error (no, or an unknown, sub-command; a bad or
// missing option or value); 4 a run (`rig`, `launch`) completed but its health verdict failed
// (thresholds of its `health` section exceeded, docs/rig.md). `launch` ends with 128 + N when
// stopped by signal N, and `compose --check` with 1 when a committed file is stale.
#include <exception>
#include <iostream>

#include "commands.hpp"
#include "hasel/version.hpp"

namespace {
constexpr int kExitFailure = 1;
constexpr int kExitUsage = 2;
}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"hasel: HASEL actuator model, control and identification tools"};
  app.footer(
      "Exit status: 0 success; 1 the command failed (the error is printed); 2 usage error (no "
      "or unknown sub-command, bad option or value); 4 a run's health verdict failed (`rig`, "
      "`launch`). `launch`: 128+N when stopped by signal N; "
      "`compose --check`: 1 when a file is stale.\n"
      "Data (deploy/): $HASEL_DATA_DIR, else <prefix>/share/hasel-rig beside this executable.\n");
  app.set_version_flag("--version", hasel::version());
  app.require_subcommand(1);
  app.option_defaults()->always_capture_default();  // every option's default in --help
  hasel::cli::register_simulate(app);
  hasel::cli::register_open_loop_demo(app);
  hasel::cli::register_experiment(app);
  hasel::cli::register_tune(app);
  hasel::cli::register_identify(app);
  hasel::cli::register_diagnose(app);
  hasel::cli::register_export(app);
  hasel::cli::register_metrics(app);
  hasel::cli::register_rig(app);
  hasel::cli::register_launch(app);
  hasel::cli::register_compose(app);
  hasel::cli::register_container(app);
  hasel::cli::register_dashboard(app);
  hasel::cli::register_foxglove(app);
  hasel::cli::register_observe(app);
  hasel::cli::register_replay(app);
  hasel::cli::register_plot(app);
  hasel::cli::register_security(app);
  hasel::cli::register_estop(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    // --help and --version are ParseErrors with exit code 0; every other one is a usage error.
    return app.exit(e) == 0 ? 0 : kExitUsage;
  } catch (const hasel::cli::UnhealthyRun& e) {
    std::cerr << "hasel: " << e.what() << "\n";
    return hasel::deploy::kUnhealthyExit;
  } catch (const std::exception& e) {
    std::cerr << "hasel: error: " << e.what() << "\n";
    return kExitFailure;
  }
  return 0;
}
