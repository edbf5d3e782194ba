// The security monitor (security.hpp): Cyclone's discovery trace of the secured domains,
// parsed for participants it refused.
#include <dds/ddsrt/log.h>

#include <atomic>
#include <chrono>
#include <iostream>
#include <mutex>

#include "hasel/dds/security.hpp"

namespace hasel::dds {
namespace {

// The token after `key` up to `end` (exclusive), or empty.
std::string_view after(std::string_view text, std::string_view key, char end) {
  const auto at = text.find(key);
  if (at == std::string_view::npos) return {};
  const auto from = at + key.size();
  const auto to = text.find(end, from);
  return text.substr(from, to == std::string_view::npos ? std::string_view::npos : to - from);
}

bool is_guid(std::string_view g) {
  int colons = 0;
  for (char c : g) {
    if (c == ':') {
      ++colons;
    } else if (!((c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'))) {
      return false;
    }
  }
  return colons == 3 && g.size() >= 7;
}

std::string trimmed(std::string_view s) {
  while (!s.empty() && (s.back() == '\n' || s.back() == ' ' || s.back() == '\r'))
    s.remove_suffix(1);
  return std::string(s);
}

int64_t steady_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::steady_clock::now().time_since_epoch())
      .count();
}

// The domain a trace line is attributed to: Cyclone 0.10.2 leaves dds_log_data_t::domid unset
// for trace lines (measured: arbitrary values, the right id now and then), so the line is
// the last monitored domain's; only secured domains trace (kSecurityMonitorTracing), and a
// service has one.
std::atomic<uint32_t>& monitored_domain() {
  static std::atomic<uint32_t> d{0};
  return d;
}

void trace_sink(void*, const dds_log_data_t* d) {
  security_monitor().consume(monitored_domain().load(), std::string_view(d->message, d->size),
                             steady_ns());
}

}  // namespace

void SecurityMonitor::set_log(std::function<void(const std::string&)> log) {
  std::lock_guard<std::mutex> lk(mu_);
  log_ = std::move(log);
}

void SecurityMonitor::log(const std::string& line) {
  if (log_) {
    log_(line);
  } else {
    std::cerr << (line + "\n") << std::flush;  // one write: processes may share stderr
  }
}

void SecurityMonitor::refuse(const std::string& guid, Remote& r, const std::string& why) {
  r.state = Remote::State::kRefused;
  const std::string who = guid + " (process " + (r.process.empty() ? "?" : r.process) + ", pid " +
                          (r.pid.empty() ? "?" : r.pid) + ", domain " + std::to_string(r.domain) +
                          ")";
  std::string line;
  if (r.secure) {
    ++counts_.not_authenticated;
    line = "DDS Security: participant " + who + " not authenticated: " + why;
  } else {
    ++counts_.unauthenticated;
    line = "DDS Security: refused participant " + who + ": " + why;
  }
  counts_.refused.push_back(line);
  log(line);
}

void SecurityMonitor::expire(int64_t now_ns) {
  for (auto& [guid, r] : remotes_) {
    if (r.state == Remote::State::kPending && now_ns - r.seen_ns > kAuthTimeoutNs) {
      refuse(guid, r,
             "no handshake completed within " + std::to_string(kAuthTimeoutNs / 1'000'000'000) +
                 " s" +
                 (last_failure_.empty() ? "" : " (last handshake failure: " + last_failure_ + ")"));
    }
  }
}

void SecurityMonitor::consume(uint32_t domain, std::string_view text, int64_t now_ns) {
  std::lock_guard<std::mutex> lk(mu_);
  active_ = true;
  // A remote participant's first announcement.
  if (const auto spdp = text.find("SPDP ST0 "); spdp != std::string_view::npos) {
    const std::string_view rest = text.substr(spdp + 9);
    const std::string_view guid = rest.substr(0, rest.find(' '));
    const auto is_new = rest.find(" NEW");
    if (is_guid(guid) && is_new != std::string_view::npos &&
        remotes_.find(std::string(guid)) == remotes_.end()) {
      Remote r;
      r.domain = domain;
      r.secure = rest.substr(0, is_new).find("(secure)") != std::string_view::npos;
      r.process = std::string(after(rest, "\"__ProcessName\":\"", '"'));
      r.pid = std::string(after(rest, "\"__Pid\":\"", '"'));
      r.seen_ns = now_ns;
      ++counts_.participants_seen;
      auto& slot = remotes_[std::string(guid)] = r;
      if (!slot.secure) refuse(std::string(guid), slot, "no DDS Security (unauthenticated)");
    }
  }
  // The end of a handshake: "handshake (lguid=L rguid=R) succeeded" (or "failed").
  if (text.find("handshake") != std::string_view::npos) {
    const std::string guid(after(text, "rguid=", ')'));
    const auto it = remotes_.find(guid);
    if (it != remotes_.end() && it->second.state == Remote::State::kPending) {
      if (text.find("succeeded") != std::string_view::npos) {
        it->second.state = Remote::State::kAuthenticated;
        ++counts_.authenticated;
      } else if (text.find("failed") != std::string_view::npos) {
        refuse(guid, it->second, "its handshake failed");
      }
    }
    // Cyclone's warning of a handshake that failed here: it names the reason, not the peer.
    if (guid.empty()) {
      const auto f = text.find("failed: ");
      if (f != std::string_view::npos) {
        ++counts_.handshake_failures;
        last_failure_ = trimmed(text.substr(f + 8));
        if (!failure_reasons_logged_[last_failure_]) {
          failure_reasons_logged_[last_failure_] = true;
          log("DDS Security: handshake failed: " + last_failure_);
        }
      }
    }
  }
  // A remote participant gone (disposed or its lease expired).
  if (const std::string guid(after(text, "delete_proxy_participant_by_guid(", ')'));
      !guid.empty()) {
    const auto it = remotes_.find(guid);
    if (it != remotes_.end()) {
      if (it->second.state == Remote::State::kPending) {
        refuse(
            guid, it->second,
            "left without completing the handshake" +
                (last_failure_.empty() ? "" : " (last handshake failure: " + last_failure_ + ")"));
      }
      remotes_.erase(it);
    }
  }
  if (text.find("Access control does not allow remote ") != std::string_view::npos)
    ++counts_.refused_endpoints;
  expire(now_ns);
}

SecurityReport SecurityMonitor::report(int64_t now_ns) {
  std::lock_guard<std::mutex> lk(mu_);
  expire(now_ns);
  SecurityReport r = counts_;
  r.active = active_;
  return r;
}

SecurityMonitor& security_monitor() {
  static SecurityMonitor m;
  return m;
}

void install_security_monitor(uint32_t domain) {
  monitored_domain().store(domain);
  security_monitor().set_active();
  static std::once_flag once;
  std::call_once(once, [] { dds_set_trace_sink(&trace_sink, nullptr); });
}

SecurityReport security_report() { return security_monitor().report(steady_ns()); }

}  // namespace hasel::dds
