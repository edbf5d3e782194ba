// The tables of a run's metrics as `hasel metrics` and `hasel experiment` print them: one row
// per plateau (error ratio, settling, overshoot), per sine (amplitude ratio, lag), per load step.
#pragma once

#include "hasel/control/metrics.hpp"

namespace hasel::cli {

void print_metric_tables(const control::Metrics& m);

}  // namespace hasel::cli
