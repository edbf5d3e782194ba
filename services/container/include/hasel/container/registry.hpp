// The services a container can run as components: name -> run function. A service's run
// function is its whole main after the command line (services/<name>/<name>_dds.hpp); its
// executable and a container call the same one.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "hasel/service/args.hpp"
#include "hasel/service/signals.hpp"

namespace hasel::container {

using RunFn = std::function<int(const service::Options&, service::Signals&)>;

struct ServiceEntry {
  std::string name;         ///< "controller", ... (the executable's name)
  std::string description;  ///< its --help line
  RunFn run;
};

/// The five loop services, in the order of a rig's start (the recorder runs as its own process:
/// it has its own command line and writes a file the launcher waits for).
const std::vector<ServiceEntry>& service_registry();

/// The entry of `name`, or nullptr.
const ServiceEntry* find_service(const std::string& name);

/// "reference_generator, sensor_acquisition, ..." for messages.
std::string service_names();

}  // namespace hasel::container
