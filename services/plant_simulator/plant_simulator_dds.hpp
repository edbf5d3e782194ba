// The plant_simulator service on DDS: its configuration, ports and loop around the node.
#pragma once

#include "hasel/service/args.hpp"
#include "hasel/service/signals.hpp"

namespace hasel::services {

/// What the service does (its --help line).
inline constexpr const char* kPlantSimulatorDescription =
    "Simulated rig and clock master: DacCommand -> AdcFrame, SimTruth.";

/// Runs the service for one parsed command line until it ends; returns the exit status.
/// Throws on bad configuration or a failed run (service::run_main maps both to a status).
int run_plant_simulator(const service::Options& opt, service::Signals& sig);

}  // namespace hasel::services
