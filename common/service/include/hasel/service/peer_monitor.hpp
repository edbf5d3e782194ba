// Peers: everyone's heartbeats (who is RUNNING, who has ended) and waiting for matched endpoints.
#pragma once

#include <functional>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "hasel/dds/dds.hpp"
#include "hasel/service/signals.hpp"

namespace hasel::service {

/// Reads everyone's heartbeats: which peers are RUNNING, and whether one has stopped.
class PeerMonitor {
 public:
  explicit PeerMonitor(const dds::DomainParticipant& pp);
  dds::DataReader<msg::Heartbeat>& reader() { return reader_; }
  /// Takes the new heartbeats and updates the table.
  void poll();
  bool running(const std::string& instance) const;
  /// STOPPING or FAILED, or its writer is gone (after having been seen).
  bool ended(const std::string& instance) const;
  std::vector<std::string> missing(const std::vector<std::string>& instances) const;
  /// Ended without a clean stop: its heartbeat said FAILED, or its writer went away (killed,
  /// crashed: the liveliness lease ran out) while it was not STOPPING. "" if not; else why.
  std::string died(const std::string& instance) const;
  /// The run's t = 0 its last heartbeat carried (CLOCK_REALTIME), 0 if none or not seen.
  int64_t run_start_ns(const std::string& instance) const;
  /// When it ended (CLOCK_REALTIME ns): the source time of its first STOPPING/FAILED
  /// heartbeat, or when this monitor saw its writer go; 0 while it has not ended.
  int64_t ended_at_ns(const std::string& instance) const;

 private:
  struct Peer {
    hasel_ServiceState state = hasel_SERVICE_STARTING;
    bool gone = false;
    int64_t run_start_ns = 0;
    int64_t ended_ns = 0;
  };
  dds::Topic<msg::Heartbeat> topic_;
  dds::DataReader<msg::Heartbeat> reader_;
  std::vector<std::pair<std::string, Peer>> peers_;
  Peer* find(const std::string& name);
  const Peer* find(const std::string& name) const;
};

/// Polls `ready()` every few ms until true, the stop signal, or the timeout (-> false).
bool wait_until(const std::function<bool()>& ready, double timeout_s, const Signals& sig);

template <typename T>
uint32_t ep_matched(const dds::DataReader<T>& r) {
  return r.matched_writers();
}
template <typename T>
uint32_t ep_matched(const dds::DataWriter<T>& w) {
  return w.matched_readers();
}

/// Throws std::runtime_error("<what>: no matched <topic> ... after N s") on timeout.
template <typename Endpoint>
void require_matched(const Endpoint& ep, const char* what, double timeout_s, const Signals& sig) {
  if (!wait_until([&] { return ep_matched(ep) > 0; }, timeout_s, sig) && !sig.stop_requested()) {
    throw std::runtime_error(std::string("no peer for ") + what + " (" + ep.topic_name() +
                             ") after " + std::to_string(timeout_s) + " s");
  }
}

}  // namespace hasel::service
