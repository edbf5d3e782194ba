// The exit of a service main: the summary line and the exit status of each kind of error.
#pragma once

#include <functional>
#include <nlohmann/json.hpp>
#include <stdexcept>
#include <string>

#include "hasel/service/args.hpp"
#include "hasel/service/signals.hpp"

namespace hasel::service {

/// Prints one JSON line "<instance> summary {...}" to stderr (what the services report at exit).
void print_summary(const std::string& instance, const nlohmann::json& j);
/// The same, ending with the service's health verdict against the configuration's `health`
/// thresholds: the summary's "health" member ({"pass", "exceeded", ...}) and the lines
/// "<instance>: health: PASS|FAIL ...". The exit status stays the service's: the run
/// (hasel rig, hasel launch) judges every summary and fails on an unhealthy one.
void print_summary(const Common& c, nlohmann::json j);

/// Wraps a service main: catches ConfigError / other errors, prints them, returns the status
/// (0 ok, 2 bad config, 1 runtime error, 3 peer timeout or a peer that died).
class PeerTimeout : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};
int run_main(const std::string& service, const std::function<int()>& body);

/// A whole service main: Signals::install() first, then parse_args (help: exit 0), then `body`
/// under run_main.
int serve(int argc, char** argv, const std::string& service, const std::string& description,
          const std::function<int(const Options&, Signals&)>& body);

}  // namespace hasel::service
