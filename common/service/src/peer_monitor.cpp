#include "hasel/service/peer_monitor.hpp"

#include <chrono>
#include <thread>

#include "hasel/service/clock.hpp"

namespace hasel::service {

PeerMonitor::PeerMonitor(const dds::DomainParticipant& pp)
    : topic_(pp), reader_(pp, topic_, dds::qos_for(dds::Profile::kStatus).keep_last(4)) {}

PeerMonitor::Peer* PeerMonitor::find(const std::string& name) {
  for (auto& p : peers_) {
    if (p.first == name) return &p.second;
  }
  return nullptr;
}
const PeerMonitor::Peer* PeerMonitor::find(const std::string& name) const {
  for (const auto& p : peers_) {
    if (p.first == name) return &p.second;
  }
  return nullptr;
}

void PeerMonitor::poll() {
  for (const auto& s : reader_.take_with_info()) {
    const std::string name(dds::get_string(s.data.service));
    Peer* p = find(name);
    if (!p) {
      peers_.push_back({name, Peer{}});
      p = &peers_.back().second;
    }
    if (s.info.valid_data) {
      p->state = s.data.state;
      p->gone = false;
      p->run_start_ns = s.data.run_start_ns;
      const bool end = p->state == hasel_SERVICE_STOPPING || p->state == hasel_SERVICE_FAILED;
      if (end && p->ended_ns == 0) p->ended_ns = s.data.source_time_ns;
      if (!end) p->ended_ns = 0;
    } else if (s.info.instance_state != dds::InstanceState::kAlive) {
      p->gone = true;
      if (p->ended_ns == 0) p->ended_ns = realtime_ns();
    }
  }
}

int64_t PeerMonitor::run_start_ns(const std::string& instance) const {
  const Peer* p = find(instance);
  return p ? p->run_start_ns : 0;
}

bool PeerMonitor::running(const std::string& instance) const {
  const Peer* p = find(instance);
  return p && !p->gone && p->state == hasel_SERVICE_RUNNING;
}

bool PeerMonitor::ended(const std::string& instance) const {
  const Peer* p = find(instance);
  return p && (p->gone || p->state == hasel_SERVICE_STOPPING || p->state == hasel_SERVICE_FAILED);
}

std::string PeerMonitor::died(const std::string& instance) const {
  const Peer* p = find(instance);
  if (!p) return {};
  if (p->state == hasel_SERVICE_FAILED) return "its heartbeat reported FAILED";
  if (p->gone && p->state != hasel_SERVICE_STOPPING) {
    return "its heartbeat ended without STOPPING: killed or crashed";
  }
  return {};
}

int64_t PeerMonitor::ended_at_ns(const std::string& instance) const {
  const Peer* p = find(instance);
  return p && ended(instance) ? p->ended_ns : 0;
}

std::vector<std::string> PeerMonitor::missing(const std::vector<std::string>& instances) const {
  std::vector<std::string> out;
  for (const auto& i : instances) {
    if (!running(i)) out.push_back(i);
  }
  return out;
}

bool wait_until(const std::function<bool()>& ready, double timeout_s, const Signals& sig) {
  const int64_t deadline = monotonic_ns() + static_cast<int64_t>(timeout_s * 1e9);
  while (!ready()) {
    if (sig.stop_requested() || monotonic_ns() >= deadline) return false;
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  return true;
}

}  // namespace hasel::service
