// `hasel estop [--actuator N] [--release]`: the operator's e-stop on hasel/sys/estop.
//
// Waits for an amplifier's AmplifierStatus, publishes one EStop sample
// (tools/dashboard/operator_estop.hpp) as source "operator-<user>" for one actuator or all,
// waits until every EStop reader acknowledged it and until the addressed amplifiers report
// ESTOP, and prints their status; exits 1 (naming what) when any of that does not happen
// within --timeout. The amplifier latches the stop until its process restarts; --release
// writes this source's release, which re-arms nothing. Under DDS Security the participant uses the
// identity operator of
// --security DIR (or $HASEL_SECURITY_DIR), the only identity besides the controller allowed to
// write EStop.
#include <chrono>
#include <iostream>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>

#include "commands.hpp"
#include "operator_estop.hpp"

namespace hasel::cli {

namespace {

struct EStopArgs {
  int domain = 42;  // hasel rig's and the dashboard's default
  std::string tag;
  long actuator = -1;  // -1: all actuators
  bool release = false;
  std::string reason = "operator e-stop";
  double timeout_s = 10;
  std::string security_dir;  // hasel security init DIR: use its "operator" identity
};

std::string seconds(double s) {
  std::ostringstream o;
  o << s;
  return o.str();
}

std::string where(const EStopArgs& a) {
  return "domain " + std::to_string(a.domain) + (a.tag.empty() ? "" : " tag " + a.tag);
}

void run_estop(const EStopArgs& a) {
  dashboard::OperatorEStopOptions o;
  o.domain = a.domain;
  o.tag = a.tag;
  o.security = dashboard::operator_security(a.security_dir);
  dashboard::OperatorEStop estop(o);
  const auto timeout = std::chrono::milliseconds(static_cast<int64_t>(a.timeout_s * 1000));
  // A stop needs an amplifier to stop (its status shows one runs); a release, a reader.
  if (!a.release && !estop.wait_for_amplifier(timeout))
    throw std::runtime_error("no amplifier (no AmplifierStatus) on " + where(a) +
                             " within --timeout " + seconds(a.timeout_s) +
                             " s: nothing was stopped");
  if (a.release && !estop.wait_for_readers(1, timeout))
    throw std::runtime_error("no EStop reader on " + where(a) + " within --timeout " +
                             seconds(a.timeout_s) + " s: nothing was released");
  const dashboard::EStopResult r = estop.send(a.actuator, !a.release, a.reason, timeout);
  if (!r.acknowledged) throw std::runtime_error("the EStop sample was " + r.error);
  std::cout << (a.release ? "released" : "e-stop") << " from " << r.source << " for "
            << (a.actuator < 0 ? std::string("all actuators")
                               : "actuator " + std::to_string(a.actuator))
            << ": acknowledged by " << r.matched << " reader(s)\n";
  if (a.release) return;
  const dashboard::StopConfirmation c = estop.confirm_stopped(a.actuator, timeout);
  for (const auto& [id, s] : c.amplifiers) {
    std::cout << "  actuator " << id << ": " << msg::amplifier_state_name(s.state) << ", output "
              << s.output_V << " V"
              << (s.state == hasel_AMPLIFIER_ESTOP && s.output_V != 0.0 ? ", ramping to 0 V" : "")
              << " (" << dds::get_string(s.reason) << ")\n";
  }
  if (!c.confirmed) {
    std::string ids;
    for (uint32_t id : c.not_stopped) ids += (ids.empty() ? "" : ", ") + std::to_string(id);
    throw std::runtime_error("actuator(s) " + ids + " did not report ESTOP within --timeout " +
                             seconds(a.timeout_s) + " s");
  }
}

}  // namespace

void register_estop(CLI::App& app) {
  auto a = std::make_shared<EStopArgs>();
  auto* sub =
      app.add_subcommand("estop", "Operator e-stop: latch every (or one) amplifier output at 0 V.");
  sub->add_option("--domain", a->domain, "DDS domain id of the deployment")
      ->capture_default_str()
      ->check(CLI::Range(0, 232));
  sub->add_option("--tag", a->tag, "discovery tag of the deployment [A-Za-z0-9_.-]");
  sub->add_option("--actuator", a->actuator, "only this actuator (default: all)")
      ->check(CLI::Range(0L, dashboard::kMaxActuatorId))
      ->default_str("all");
  sub->add_flag("--release", a->release,
                "write this operator's release (recorded; re-arms nothing: an amplifier re-arms "
                "only when it restarts)");
  sub->add_option("--reason", a->reason, "reason in the EStop sample");
  sub->add_option("--timeout", a->timeout_s, "seconds to wait for the amplifiers")
      ->check(CLI::PositiveNumber);
  sub->add_option("--security", a->security_dir,
                  "DDS Security: the `hasel security init` folder; joins as identity operator. "
                  "Default: $HASEL_SECURITY_IDENTITY_DIR (an identity folder), else "
                  "$HASEL_SECURITY_DIR/operator, if set")
      ->check(CLI::ExistingDirectory);
  sub->callback([a] { run_estop(*a); });
}

}  // namespace hasel::cli
