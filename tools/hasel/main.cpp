// hasel: offline command-line tool (simulate, ...). See README "Command-line tool".
#include <exception>
#include <iostream>

#include "commands.hpp"

int main(int argc, char** argv) {
  CLI::App app{"hasel: HASEL actuator model, control and identification tools"};
  app.require_subcommand(1);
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
    return app.exit(e);
  } catch (const std::exception& e) {
    std::cerr << "hasel: error: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
