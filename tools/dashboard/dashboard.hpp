// The live dashboard's server: a read-only tap on the rig's domain (observe::Tap) feeding an
// observe::LiveState, and an HTTP server on 127.0.0.1 (cpp-httplib) that serves the bundled
// page (web/, built by npm + esbuild into <hasel dir>/web) and pushes updates to it as
// Server-Sent Events.
//
// What it reads: by default the recorder's decimated Observation topic (observe/observation.hpp,
// ~40 per second and actuator) and the heartbeats, nothing else: the 1 kHz streams never reach
// this process, so it costs the rig little CPU (docs/observe.md has the figures). With
// `raw_topics` (a domain without a recorder) it subscribes to Reference, Measurement,
// VoltageCommand and the status topics themselves and decimates here.
//
//   GET /              the page (index.html and its assets from the web directory)
//   GET /api/events    text/event-stream: one `data: <update JSON>` event every 1/update_hz s
//                      (the tap drained just before it),
//                      each with the trace points the client has not had (decimated, see
//                      LiveState), the latest sample of each per-actuator topic, the services'
//                      heartbeats and the counters
//   GET /api/state     one update with the whole kept trace, as JSON
//   GET /api/info      domain, tag, partitions, rates, source (observation or raw topics),
//                      whether the e-stop button is on
//   POST /api/estop    (only with `estop`) latch every amplifier (or body {"actuator": N})
//                      at 0 V: operator_estop.hpp. Writes the EStop, waits up to 2 s for its
//                      acknowledgements and then up to 2 s for the addressed amplifiers'
//                      AmplifierStatus to say ESTOP (for all: from every matched amplifier
//                      process). Answers JSON {source, actuator, matched, acknowledged,
//                      confirmed, stopped, not_stopped, unheard_amplifiers, output_V, error
//                      [, warning]}: 200 when every addressed amplifier reports ESTOP, 503 when
//                      no amplifier reports a status (the stop is held on the topic for any that
//                      starts while this dashboard runs), 504 when one did not report ESTOP in
//                      time, 500 when the write failed; 403 without `estop` or from another
//                      page's origin. A body that cannot be read (not {} / {"actuator": N,
//                      "reason": "..."}) stops every actuator, and `warning` says why. Every
//                      answer is logged on stderr.
// Origin: a request that carries one is taken only from the page's own origin (http://<Host>,
// Host 127.0.0.1, localhost or [::1], any port: an SSH tunnel works); browsers send an Origin
// with every POST, so another page open in the same browser cannot stop the rig. A request
// without an Origin (curl, a local script) is taken: anyone on this machine may stop the rig,
// which only ever takes it to 0 V. There is no release over HTTP. Without `estop` the
// dashboard is read-only on DDS (no writer at all).
// Only ever bound to 127.0.0.1; port 0 picks a free one (port() tells which).
#pragma once

#include <atomic>
#include <memory>
#include <string>

#include "hasel/observe/live_state.hpp"
#include "hasel/observe/tap.hpp"

namespace hasel::dashboard {

struct DashboardOptions {
  observe::TapOptions tap;
  observe::LiveConfig live;
  int port = 0;
  std::string web_dir;    // "" = default_web_dir()
  double update_hz = 30;  // SSE events per second per client
  // How often the tap is drained while no page is open (an open event stream drains it
  // before each of its events).
  double poll_ms = 100;
  std::string recording;    // a recording being written: its losses are shown (optional)
  bool raw_topics = false;  // read the rig topics instead of the Observation topic
  // The e-stop button: an EStop writer (operator_estop.hpp) on the tap's domain, tag and
  // security files; on a secured domain those must be identity operator's
  // (operator_security()), the tap then joins under it too. Off: no writer at all.
  bool estop = false;
  std::string estop_source;  // the EStop key; "" = "dashboard-<$USER>"
};

// <directory of the running executable>/web, where the build puts the bundled page.
std::string default_web_dir();

class Dashboard {
 public:
  // Joins the domain and binds the port; throws (naming the port or directory) on failure.
  explicit Dashboard(const DashboardOptions& options);
  ~Dashboard();
  Dashboard(const Dashboard&) = delete;
  Dashboard& operator=(const Dashboard&) = delete;

  int port() const;
  std::string url() const;  // http://127.0.0.1:<port>/
  // Serves until `stop` becomes true.
  void run(const std::atomic<bool>& stop);
  const observe::LiveState& state() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace hasel::dashboard
