// The controller service on DDS: its configuration, ports and loop around the node.
#pragma once

#include "hasel/service/args.hpp"
#include "hasel/service/signals.hpp"

namespace hasel::services {

/// What the service does (its --help line).
inline constexpr const char* kControllerDescription =
    "Reference + Measurement -> VoltageCommand, ControllerStatus (IDA-PBC).";

/// Runs the service for one parsed command line until it ends; returns the exit status.
/// Throws on bad configuration or a failed run (service::run_main maps both to a status).
int run_controller(const service::Options& opt, service::Signals& sig);

}  // namespace hasel::services
