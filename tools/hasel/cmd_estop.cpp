// `hasel estop [--actuator N] [--release]`: the operator's e-stop on hasel/sys/estop.
//
// Publishes one EStop sample (reliable, transient-local, keyed by source) as source
// "operator-<user>" for one actuator or all, waits until the amplifier services have matched
// and acknowledged it, then reports the AmplifierStatus they publish (ESTOP expected). The
// amplifier latches the stop until its process restarts; --release clears this operator's latch
// on the topic (a late-joining or restarted amplifier then no longer sees it), it does not
// re-arm a running amplifier. Under DDS Security the participant uses the operator identity
// given by --security (hasel security init creates "operator"), which is the only identity
// besides the controller allowed to write EStop.
#include <dds/dds.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <iostream>
#include <map>
#include <stdexcept>
#include <string>
#include <thread>

#include "commands.hpp"
#include "hasel/dds/dds.hpp"

namespace hasel::cli {

namespace {

struct EStopArgs {
  int domain = 0;
  std::string tag;
  long actuator = -1;  // -1: all actuators
  bool release = false;
  std::string reason = "operator e-stop";
  double timeout_s = 10;
  std::string security_dir;  // hasel security init DIR: use its "operator" identity
};

std::string user_name() {
  const char* u = std::getenv("USER");
  return u && *u ? u : "unknown";
}

void run_estop(const EStopArgs& a) {
  dds::LoopbackOptions net;
  net.tag = a.tag;
  if (!a.security_dir.empty()) net.security = dds::security_files(a.security_dir, "operator");
  dds::DomainParticipant pp = dds::make_loopback_participant(static_cast<uint32_t>(a.domain), net);
  dds::Topic<msg::EStop> es_t(pp);
  dds::DataWriter<msg::EStop> es_w(pp, es_t);
  dds::Topic<msg::AmplifierStatus> st_t(pp);
  dds::DataReader<msg::AmplifierStatus> st_r(pp, st_t,
                                             dds::recorder_reader_qos(dds::Profile::kStatus));
  const auto timeout = std::chrono::milliseconds(static_cast<int64_t>(a.timeout_s * 1000));
  if (!es_w.wait_for_readers(1, timeout)) {
    throw std::runtime_error("no EStop reader (amplifier_output) on domain " +
                             std::to_string(a.domain) + (a.tag.empty() ? "" : " tag " + a.tag) +
                             " within --timeout " + std::to_string(a.timeout_s) +
                             " s: nothing was stopped");
  }
  msg::EStop e{};
  e.seq = 0;
  const int64_t now = std::chrono::duration_cast<std::chrono::nanoseconds>(
                          std::chrono::system_clock::now().time_since_epoch())
                          .count();
  e.sample_time_ns = e.source_time_ns = now;
  const std::string source = "operator-" + user_name();
  dds::set_string_truncated(e.source, source);
  e.actuator_id = a.actuator < 0 ? hasel_ALL_ACTUATORS : static_cast<uint32_t>(a.actuator);
  e.latched = !a.release;
  dds::set_string_truncated(e.reason, a.reason);
  es_w.write(e);
  const dds_return_t rc =
      dds_wait_for_acks(es_w.handle(), DDS_SECS(static_cast<int64_t>(a.timeout_s)));
  if (rc != DDS_RETCODE_OK) {
    throw std::runtime_error("the EStop sample was not acknowledged by every amplifier within " +
                             std::to_string(a.timeout_s) + " s (" + dds_strretcode(rc) + ")");
  }
  std::cout << (a.release ? "released" : "e-stop") << " from " << source << " for "
            << (a.actuator < 0 ? std::string("all actuators")
                               : "actuator " + std::to_string(a.actuator))
            << ": acknowledged by " << es_w.matched_readers() << " reader(s)\n";
  if (a.release) return;
  // What the amplifiers say (their status is decimated: give them a moment).
  std::map<uint32_t, msg::AmplifierStatus> last;
  const auto end = std::chrono::steady_clock::now() + std::chrono::milliseconds(500);
  while (std::chrono::steady_clock::now() < end) {
    for (const auto& s : st_r.take()) last[s.actuator_id] = s;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  for (const auto& [id, s] : last) {
    std::cout << "  actuator " << id << ": "
              << (s.state == hasel_AMPLIFIER_ESTOP      ? "ESTOP"
                  : s.state == hasel_AMPLIFIER_ACTIVE   ? "ACTIVE"
                  : s.state == hasel_AMPLIFIER_WATCHDOG ? "WATCHDOG"
                                                        : "INACTIVE")
              << ", output " << s.output_V << " V (" << dds::get_string(s.reason) << ")\n";
  }
}

}  // namespace

void register_estop(CLI::App& app) {
  auto a = std::make_shared<EStopArgs>();
  auto* sub =
      app.add_subcommand("estop", "Operator e-stop: latch every (or one) amplifier output at 0 V.");
  sub->add_option("--domain", a->domain, "DDS domain id of the deployment")->default_val(0);
  sub->add_option("--tag", a->tag, "discovery tag of the deployment [A-Za-z0-9_.-]");
  sub->add_option("--actuator", a->actuator, "only this actuator (default: all)")
      ->check(CLI::NonNegativeNumber);
  sub->add_flag("--release", a->release,
                "clear this operator's latch on the topic (does not re-arm)");
  sub->add_option("--reason", a->reason, "reason in the EStop sample");
  sub->add_option("--timeout", a->timeout_s, "seconds to wait for the amplifiers")
      ->check(CLI::PositiveNumber);
  sub->add_option("--security", a->security_dir,
                  "security folder of `hasel security init` (operator identity)");
  sub->callback([a] { run_estop(*a); });
}

}  // namespace hasel::cli
