// The recorder's DDS side: one reader per topic of kAllTopics, a WaitSet loop feeding a
// RecorderNode, and the recorder's own Heartbeat.
#pragma once

#include <atomic>
#include <iosfwd>

#include "recorder_node.hpp"

namespace hasel::recorder {

// Runs until `stop` becomes true (or cfg.duration_s elapses); prints status lines and the
// final report to `out`. Returns the process exit code. Throws on setup errors.
int run_recorder(const RecorderConfig& cfg, const std::atomic<bool>& stop, std::ostream& out);

}  // namespace hasel::recorder
