// The two clocks of the services.
#pragma once

#include <cstdint>

namespace hasel::service {

int64_t realtime_ns();   ///< CLOCK_REALTIME (sample_time_ns in realtime runs)
int64_t monotonic_ns();  ///< CLOCK_MONOTONIC (periods, timeouts)

}  // namespace hasel::service
