// hasel launch's verdict on a finished run: the health checks (hasel/deploy/health.hpp) of
// every service's summary in its log (a container's components in its one log) and of the
// recording a recorder wrote (run_health.hpp: losses, tracking).
#pragma once

#include <filesystem>

#include "hasel/deploy/deployment.hpp"
#include "hasel/deploy/health.hpp"

namespace hasel::cli {

/// The run's health verdict against the plan's `health` thresholds; `run_dir` holds the run's
/// logs/<process>.log.
deploy::Verdict judge_launch(const deploy::Plan& plan, const std::filesystem::path& run_dir);

}  // namespace hasel::cli
