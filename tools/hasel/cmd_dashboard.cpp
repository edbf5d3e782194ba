// hasel dashboard: the live view of a running rig in the browser. Joins the domain as a
// read-only participant (readers only, QoS that never slows a writer: observe/tap.hpp) and
// serves the page on http://127.0.0.1:<port>/ (tools/dashboard/dashboard.hpp) until SIGINT /
// SIGTERM or --duration. With --estop it also has the e-stop button: one EStop writer, under
// the identity operator on a secured domain (tools/dashboard/operator_estop.hpp). Works the same
// for lockstep and real-time rigs. Also `hasel foxglove` (the Foxglove WebSocket bridge) and the
// dashboard child of `hasel rig/launch --dashboard`.
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "commands.hpp"
#include "dashboard.hpp"
#include "foxglove_bridge.hpp"
#include "hasel/deploy/process.hpp"
#include "operator_estop.hpp"

namespace hasel::cli {
namespace {

struct DashboardArgs {
  int domain = 42;
  std::string tag;
  std::vector<std::string> partitions = {"sim"};
  int port = 8642;
  std::string web_dir;
  std::string recording;
  double update_hz = 30;
  double decimation_ms = 5;
  double duration_s = 0;
  bool raw_topics = false;
  bool estop = false;
  std::string security_dir;
};

void run_dashboard(const DashboardArgs& a) {
  dashboard::DashboardOptions o;
  o.tap.domain = a.domain;
  o.tap.tag = a.tag;
  o.tap.partitions = a.partitions;
  o.tap.security = a.estop ? dashboard::operator_security(a.security_dir)
                           : observe::observer_security(a.security_dir);
  o.estop = a.estop;
  o.raw_topics = a.raw_topics;
  o.port = a.port;
  o.web_dir = a.web_dir;
  o.recording = a.recording;
  o.update_hz = a.update_hz;
  o.live.decimation_s = a.decimation_ms * 1e-3;
  const deploy::StopSignals signals;
  dashboard::Dashboard d(o);
  std::printf("dashboard: %s  (domain %d%s%s, %s, reads %s; Ctrl-C stops)\n", d.url().c_str(),
              a.domain, a.tag.empty() ? "" : (", tag " + a.tag).c_str(),
              !o.tap.security ? ""
              : a.estop       ? ", secured as operator"
                              : ", secured as observer",
              a.estop ? "e-stop button on" : "read-only",
              a.raw_topics ? "the rig topics" : "the recorder's Observation topic");
  std::fflush(stdout);
  std::atomic<bool> stop{false};
  std::thread watch([&] {
    const auto end = std::chrono::steady_clock::now() +
                     std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                         std::chrono::duration<double>(a.duration_s));
    // 10 checks a second: a stop within 0.1 s, and few wake-ups beside the rig.
    while (!signals.received() && !(a.duration_s > 0 && std::chrono::steady_clock::now() >= end))
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    stop = true;
  });
  d.run(stop);
  watch.join();
  std::printf("dashboard: stopped after %llu samples\n",
              static_cast<unsigned long long>(d.state().samples()));
}

}  // namespace

void register_dashboard(CLI::App& app) {
  auto a = std::make_shared<DashboardArgs>();
  auto* sub = app.add_subcommand(
      "dashboard",
      "live view of a running rig in the browser (a read-only DDS participant; with --estop "
      "also an e-stop button), served on http://127.0.0.1:PORT/");
  sub->add_option("--domain", a->domain, "DDS domain id")
      ->capture_default_str()
      ->check(CLI::Range(0, 232));
  sub->add_option("--tag", a->tag, "discovery tag of the rig (hasel rig prints it)");
  sub->add_option("--partition", a->partitions,
                  "deployment partition(s) of device/simulation topics (sim, rig, shadow)")
      ->capture_default_str();
  sub->add_option("--port", a->port, "TCP port on 127.0.0.1 (0 = any free one)")
      ->capture_default_str()
      ->check(CLI::Range(0, 65535));
  sub->add_option("--web-dir", a->web_dir,
                  "folder of the bundled page (default: web/ beside hasel)")
      ->check(CLI::ExistingDirectory);
  sub->add_option("--recording", a->recording,
                  "recording being written (shows the recorder's losses)");
  sub->add_option("--rate", a->update_hz, "updates per second pushed to the page")
      ->capture_default_str()
      ->check(CLI::Range(1.0, 200.0));
  sub->add_option("--decimation-ms", a->decimation_ms,
                  "one plotted point per this much sample time [ms]")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 10000.0));
  sub->add_option("--duration", a->duration_s, "stop after this many seconds (0 = until Ctrl-C)")
      ->check(CLI::NonNegativeNumber);
  sub->add_flag("--raw-topics", a->raw_topics,
                "subscribe to the 1 kHz rig topics instead of the recorder's decimated "
                "Observation topic (a domain without a recorder; costs the rig CPU)");
  sub->add_flag("--estop", a->estop,
                "show the e-stop button: the dashboard then writes EStop (as identity operator "
                "when secured); without it the dashboard writes nothing");
  add_security_option(sub, a->security_dir,
                      "identity observer (reads every topic, may write none), with --estop as "
                      "identity operator (may write EStop)");
  sub->callback([a] { run_dashboard(*a); });
}

}  // namespace hasel::cli

namespace hasel::cli {

void add_security_option(CLI::App* sub, std::string& dir, const std::string& identities) {
  sub->add_option("--security", dir,
                  "DDS Security: the `hasel security init` folder; joins as " + identities +
                      ". Default: $HASEL_SECURITY_DIR if set")
      ->check(CLI::ExistingDirectory);
}

std::unique_ptr<deploy::ChildProcess> start_dashboard_child(const DashboardChild& c) {
  deploy::ProcessSpec spec;
  spec.name = "dashboard";
  spec.exe = std::filesystem::read_symlink("/proc/self/exe").string();
  spec.args = {"dashboard", "--domain", std::to_string(c.domain), "--port", std::to_string(c.port)};
  if (!c.tag.empty()) spec.args.insert(spec.args.end(), {"--tag", c.tag});
  if (!c.partition.empty()) spec.args.insert(spec.args.end(), {"--partition", c.partition});
  if (!c.recording.empty()) spec.args.insert(spec.args.end(), {"--recording", c.recording});
  if (c.estop) spec.args.push_back("--estop");
  spec.env = c.env;
  spec.log_file = c.log_file;
  auto child = std::make_unique<deploy::ChildProcess>(spec);
  // Its first line names the URL (or the error, e.g. a port in use).
  const auto end = std::chrono::steady_clock::now() + std::chrono::seconds(20);
  for (;;) {
    const std::string log = deploy::read_file(c.log_file);
    const auto at = log.find("http://127.0.0.1:");
    if (at != std::string::npos && log.find('\n', at) != std::string::npos) {
      std::printf("%s: dashboard %s (log %s)\n", c.who.c_str(),
                  log.substr(at, log.find_first_of(" \n", at) - at).c_str(), c.log_file.c_str());
      std::fflush(stdout);
      return child;
    }
    if (auto st = child->wait(0.05))
      throw std::runtime_error("--dashboard: " + deploy::describe_exit("hasel dashboard", *st) +
                               ": " + log);
    if (std::chrono::steady_clock::now() > end)
      throw std::runtime_error("--dashboard: no URL from hasel dashboard within 20 s (log " +
                               c.log_file + ")");
  }
}

}  // namespace hasel::cli

// hasel foxglove: the Foxglove WebSocket bridge (tools/dashboard/foxglove_bridge.hpp).

namespace hasel::cli {

void register_foxglove(CLI::App& app) {
  struct Args {
    int domain = 42;
    std::string tag;
    std::vector<std::string> partitions = {"sim"};
    int port = 8765;
    double duration_s = 0;
    std::string security_dir;
  };
  auto a = std::make_shared<Args>();
  auto* sub = app.add_subcommand(
      "foxglove",
      "Foxglove WebSocket server (ws://127.0.0.1:PORT) of a running rig for Foxglove "
      "Studio / PlotJuggler (read-only DDS participant)");
  sub->add_option("--domain", a->domain, "DDS domain id")
      ->capture_default_str()
      ->check(CLI::Range(0, 232));
  sub->add_option("--tag", a->tag, "discovery tag of the rig (hasel rig prints it)");
  sub->add_option("--partition", a->partitions,
                  "deployment partition(s) of device/simulation topics")
      ->capture_default_str();
  sub->add_option("--port", a->port, "TCP port on 127.0.0.1 (0 = any free one)")
      ->capture_default_str()
      ->check(CLI::Range(0, 65535));
  sub->add_option("--duration", a->duration_s, "stop after this many seconds (0 = until Ctrl-C)")
      ->check(CLI::NonNegativeNumber);
  add_security_option(sub, a->security_dir);
  sub->callback([a] {
    dashboard::FoxgloveOptions o;
    o.tap.domain = a->domain;
    o.tap.tag = a->tag;
    o.tap.partitions = a->partitions;
    o.tap.security = observe::observer_security(a->security_dir);
    o.port = a->port;
    const deploy::StopSignals signals;
    dashboard::FoxgloveBridge b(o);
    std::printf("foxglove: %s  (domain %d%s, read-only; Ctrl-C stops)\n", b.url().c_str(),
                a->domain, a->tag.empty() ? "" : (", tag " + a->tag).c_str());
    std::fflush(stdout);
    std::atomic<bool> stop{false};
    std::thread watch([&] {
      const auto end = std::chrono::steady_clock::now() +
                       std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                           std::chrono::duration<double>(a->duration_s));
      while (!signals.received() && !(a->duration_s > 0 && std::chrono::steady_clock::now() >= end))
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
      stop = true;
    });
    b.run(stop);
    watch.join();
    std::printf("foxglove: stopped after %llu messages sent\n",
                static_cast<unsigned long long>(b.sent()));
  });
}

}  // namespace hasel::cli
