// Applies a deployment's real-time options (hasel/deploy/realtime.hpp) to this service process,
// at start, before its participant exists (so Cyclone's threads inherit policy and affinity):
// sched_setaffinity, sched_setscheduler (SCHED_FIFO / SCHED_RR at the priority), mlockall.
// What the process may not do (no CAP_SYS_NICE / CAP_IPC_LOCK in a container, a CPU that is not
// there) is a warning naming the option and the error, and the service runs without it.
#pragma once

#include <ostream>
#include <string>

#include "hasel/deploy/realtime.hpp"

namespace hasel::service {

/// The options in force afterwards (a refused one reset to its default) ; one line on `log`
/// per applied option group and per fallback, prefixed "<instance>: realtime: ".
deploy::RealtimeOptions apply_realtime(const deploy::RealtimeOptions& wanted,
                                       const std::string& instance, std::ostream& log);

/// The options of the environment (deploy::kRealtimeEnv, set by hasel launch / compose), or
/// the defaults when it is unset. A malformed value throws std::runtime_error naming it.
deploy::RealtimeOptions realtime_from_env();

}  // namespace hasel::service
