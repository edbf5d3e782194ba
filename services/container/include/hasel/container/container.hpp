// A container: several services as components of one process (`hasel container`), the
// pattern of ROS 2 component containers. Each component runs its service's run function (the
// same one its executable runs) on a thread of its own, with its own command line, its own
// Signals (Signals::component()) and so its own Shell: its own participant, heartbeat,
// RunConfig, node, topics, QoS and partitions, exactly as in its own process. The participants
// share the process's Cyclone domain instance (dds::Domain::acquire: one per domain id and
// process), so Cyclone delivers between components inside the process, without the loopback
// network and without waking another process.
//
// Stopping: SIGINT / SIGTERM reach every component (each stops as its process would: the
// amplifier through its 0 V exit path). A component that fails (non-zero status before any
// stop) stops the others (request_stop on each: the amplifier again through its 0 V exit)
// and the container exits with that component's status, naming it. A component still running
// stop_grace_s after the stop ends the process with status 1 (what the launcher's SIGKILL
// does to a process that does not stop).
//
// Not for DDS Security: Cyclone 0.10 configures security per domain instance, so the
// components of one process cannot hold the identities of their kinds; run_container refuses
// HASEL_SECURITY_DIR or HASEL_SECURITY_IDENTITY_DIR with more than one kind.
#pragma once

#include <iosfwd>
#include <string>
#include <vector>

#include "hasel/container/registry.hpp"
#include "hasel/service/args.hpp"
#include "hasel/service/signals.hpp"

namespace hasel::container {

struct Component {
  std::string service;            ///< a name of service_registry()
  std::vector<std::string> args;  ///< its command line, as its executable would get it
};

/// The components of `hasel container --services LIST SHARED... [--for SERVICE ARG...]...`:
/// `services` in their order; each gets `rest` up to the first "--for" (the shared arguments),
/// then the arguments of its own "--for" segments, each option of which replaces the shared
/// one of the same name (every service option takes one value). Throws service::UsageError for
/// an unknown or repeated service, or a --for naming a service not in `services`.
std::vector<Component> make_components(const std::vector<std::string>& services,
                                       const std::vector<std::string>& rest);

struct ContainerOptions {
  double stop_grace_s = 10;  ///< after a stop, the components' time to end
};

/// Runs `components` until every one has ended. Returns 0 when all ended with status 0 on
/// their own; 128 + N when signal N stopped them; else the status of the first component that
/// failed. Lines "container: ..." on `log`. Parses every component's command line before the
/// first thread starts: a bad one throws service::UsageError naming the service (nothing has
/// started); --help of a component prints its help and returns 0.
int run_container(const std::vector<Component>& components, service::Signals& root,
                  const ContainerOptions& options, std::ostream& log);

}  // namespace hasel::container
