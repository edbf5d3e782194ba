// The observe tests' topic indices (observe::find_topic of the recorded topics) and 1 ms in ns.
#pragma once

#include <cstddef>
#include <cstdint>

#include "hasel/observe/sample_json.hpp"

namespace observe_test {

inline const std::size_t kMeas = *hasel::observe::find_topic("measurement");
inline const std::size_t kRef = *hasel::observe::find_topic("reference");
inline const std::size_t kCmd = *hasel::observe::find_topic("voltage_command");
inline const std::size_t kCtl = *hasel::observe::find_topic("controller_status");
inline const std::size_t kAmp = *hasel::observe::find_topic("amplifier_status");
inline const std::size_t kHb = *hasel::observe::find_topic("heartbeat");
inline const std::size_t kTruth = *hasel::observe::find_topic("truth");

constexpr int64_t kMs = 1'000'000;

}  // namespace observe_test
