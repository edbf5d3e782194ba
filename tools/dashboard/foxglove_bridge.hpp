// A Foxglove WebSocket protocol server (foxglove.websocket.v1) fed by the read-only tap, so
// Foxglove Studio or PlotJuggler (its Foxglove bridge plug-in) connect to a running rig live:
// ws://127.0.0.1:<port>. Every rig topic is advertised as one channel, encoding "json" (the
// sample as observe::sample_json writes it), schema encoding "jsonschema" from the IDL fields
// (observe::json_schema). Clients subscribe to channels; each sample then goes out as a
// binary message frame (opcode 1, subscription id, timestamp = the sample's sample_time_ns,
// JSON payload). Implemented with websocketpp + asio (Debian); bound to 127.0.0.1 only.
#pragma once

#include <atomic>
#include <memory>
#include <string>

#include "hasel/observe/tap.hpp"

namespace hasel::dashboard {

struct FoxgloveOptions {
  observe::TapOptions tap;
  int port = 8765;  // 0 = any free one
  double poll_ms = 10;
};

class FoxgloveBridge {
 public:
  explicit FoxgloveBridge(const FoxgloveOptions& options);  // binds the port; throws on failure
  ~FoxgloveBridge();
  FoxgloveBridge(const FoxgloveBridge&) = delete;
  FoxgloveBridge& operator=(const FoxgloveBridge&) = delete;

  int port() const;
  std::string url() const;  // ws://127.0.0.1:<port>
  void run(const std::atomic<bool>& stop);
  uint64_t sent() const;  // message frames sent

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace hasel::dashboard
