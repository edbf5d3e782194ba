// Shared runtime of the rig's services (see services/README.md): command line, configuration
// files with errors that name the file and the key, signals -> GuardCondition, heartbeat,
// peer waiting, the lockstep/realtime QoS choice and latency/deadline statistics.
//
// Nothing here knows about control or physics; the node classes (services/<name>/) do that
// without DDS, and each main.cpp glues a node to its ports with these helpers.
//
// This umbrella header includes every part; a file that needs one part may include it alone.
#pragma once

#include "hasel/service/args.hpp"
#include "hasel/service/clock.hpp"
#include "hasel/service/config.hpp"
#include "hasel/service/cycle_done.hpp"
#include "hasel/service/heartbeat.hpp"
#include "hasel/service/latency_stats.hpp"
#include "hasel/service/peer_monitor.hpp"
#include "hasel/service/qos.hpp"
#include "hasel/service/run_config.hpp"
#include "hasel/service/run_main.hpp"
#include "hasel/service/schedule.hpp"
#include "hasel/service/shell.hpp"
#include "hasel/service/signals.hpp"
