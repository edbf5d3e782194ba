// hasel container --services LIST [SERVICE ARGS...] [--for SERVICE ARGS...]...: runs the listed
// services as components of this one process (services/container: one thread, one Shell and
// one participant each; Cyclone delivers between them inside the process). The arguments
// after --services are every component's command line (--config, --domain, --tag, ...);
// those after "--for SERVICE" only that one's, replacing the shared option of the same name.
// Exit status: 0 when every component ended with 0; 2 a bad command line (nothing started);
// the status of the first component that failed (after stopping the others); 128 + N when
// signal N stopped them.
#include <cstdlib>
#include <iostream>
#include <memory>
#include <sstream>

#include "commands.hpp"
#include "hasel/container/container.hpp"

namespace hasel::cli {

namespace {
struct ContainerArgs {
  std::string services;
  double stop_grace_s = 10;
};

std::vector<std::string> split_list(const std::string& s) {
  std::vector<std::string> out;
  std::stringstream ss(s);
  for (std::string x; std::getline(ss, x, ',');) {
    if (x.empty()) throw service::UsageError("container: --services \"" + s + "\": an empty name");
    out.push_back(x);
  }
  return out;
}
}  // namespace

void register_container(CLI::App& app) {
  auto a = std::make_shared<ContainerArgs>();
  auto* sub = app.add_subcommand(
      "container",
      "run services as components of one process (one thread and participant each; Cyclone "
      "delivers inside the process): --services controller,amplifier_output,... then the "
      "services' own arguments (--config F --domain N --tag T ...), shared, and "
      "--for SERVICE ARGS... for one of them");
  sub->add_option("--services", a->services,
                  "comma-separated: " + container::service_names() + " (each at most once)")
      ->required();
  sub->add_option("--stop-grace", a->stop_grace_s,
                  "seconds the components get to end after a stop (then exit 1)")
      ->check(CLI::Range(0.0, 600.0));
  sub->prefix_command();  // everything from the first argument it does not know: the services'
  sub->callback([a, sub] {
    // Before any thread (Cyclone's included): the signals are handled in one sigwait thread.
    service::Signals& root = service::Signals::install();
    int rc = 0;
    try {
      const auto comps = container::make_components(split_list(a->services), sub->remaining());
      container::ContainerOptions o;
      o.stop_grace_s = a->stop_grace_s;
      rc = container::run_container(comps, root, o, std::cerr);
    } catch (const service::UsageError& e) {
      std::cerr << e.what() << "\n";
      rc = 2;
    }
    std::cout << std::flush;
    std::cerr << std::flush;
    if (rc != 0) std::exit(rc);
  });
}

}  // namespace hasel::cli
