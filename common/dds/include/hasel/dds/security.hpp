// DDS Security configuration beyond LoopbackOptions::security: the Cyclone XML fragment for
// another configuration (CYCLONEDDS_URI), how a process finds its material, and the monitor
// that makes a refused participant visible.
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "hasel/dds/domain_participant.hpp"

namespace hasel::dds {

// The environment variable naming a `hasel security init` folder: set, every service uses the
// identity of its kind from there (`hasel launch --security` and compose set it per process).
inline constexpr const char* kSecurityDirEnv = "HASEL_SECURITY_DIR";

// The Cyclone XML fragment "<CycloneDDS><Domain Id="any"><Security>...</Security>..." that
// turns DDS Security on with `files`, to append (comma-separated) to another configuration
// such as CYCLONEDDS_URI. It carries the security monitor's tracing (kSecurityMonitorTracing),
// which replaces a Tracing section of the configuration it is appended to. Throws Error
// (BAD_PARAMETER) on a path Cyclone's XML cannot carry.
std::string security_config_xml(const SecurityFiles& files);

// One identity's own folder: what a process is given when it must not see the other
// identities' keys. `hasel security init DIR` makes DIR/<identity> such a folder (mode 0700):
// cert.pem, key.pem (0600), permissions.p7s and copies of the public identity_ca.pem,
// permissions_ca.pem and governance.p7s; `hasel launch` gives each service only its own.
inline constexpr const char* kSecurityIdentityDirEnv = "HASEL_SECURITY_IDENTITY_DIR";

// The six files of `identity` in its own folder (layout above). Throws Error (BAD_PARAMETER)
// naming a missing file, a key group or others may read, or a folder they may enter.
SecurityFiles identity_folder_files(const std::string& folder, const std::string& identity);

// identity_folder_files($HASEL_SECURITY_IDENTITY_DIR, identity) when that is set, else
// security_files($HASEL_SECURITY_DIR, identity), else nullopt (neither set, or empty). Throws as
// those do (missing file, private key readable by group or others).
std::optional<SecurityFiles> security_from_env(const std::string& identity);

// ---- Refused participants ------------------------------------------------------------------
//
// Cyclone 0.10 refuses a participant without DDS Security, or one whose certificate is not
// from the identity CA, without telling the application: the first is only in its discovery
// trace ("SPDP ... NEW" without "(secure)", then "Non secure remote writer ... is not
// allowed"), the second ends in a handshake that fails on one side (a warning "Begin
// handshake reply failed: Certificate not valid ...") and, on the other, never completes. A
// secured domain of this process therefore traces the discovery and warning categories into the
// security monitor (a Cyclone trace sink, nothing written to a file), which keeps the remote
// participants of each domain, counts and logs on stderr (the service log):
//   DDS Security: refused participant G (process P, pid N, domain D): no DDS Security
//   DDS Security: participant G (process P, pid N, domain D) not authenticated: <why>
// <why> is "its handshake failed: <Cyclone's reason>" (failed here), "left without
// completing the handshake" (it went away first) or "no handshake within 10 s" (the monitor
// checks on every trace line and on every report()). Remote writers and readers refused by
// access control (an authenticated participant beyond its permissions) are counted too
// (Cyclone logs them itself: "Access control does not allow remote writer ...").

// The Tracing section a secured domain gets (loopback_config_xml, security_config_xml): the
// discovery and warning categories into the monitor's sink (a failed handshake is a warning);
// Domain installs the sink when its configuration contains it. The sink is process-wide: a
// Tracing/OutputFile of another domain in the same process then receives nothing.
inline constexpr const char* kSecurityMonitorTracing =
    "<Tracing><Category>discovery,warning</Category><OutputFile>/dev/null</OutputFile>"
    "</Tracing>";

struct SecurityReport {
  bool active = false;               // a secured domain of this process is monitored
  uint64_t participants_seen = 0;    // remote participants discovered (all domains)
  uint64_t authenticated = 0;        // of them, handshake completed
  uint64_t unauthenticated = 0;      // refused: no DDS Security at all
  uint64_t not_authenticated = 0;    // secure, but the handshake failed or never completed
  uint64_t handshake_failures = 0;   // handshake failures Cyclone reported (retries included)
  uint64_t refused_endpoints = 0;    // remote writers/readers refused by access control
  std::vector<std::string> refused;  // one line per refused participant (as logged)
  uint64_t refused_participants() const { return unauthenticated + not_authenticated; }
};

class SecurityMonitor {
 public:
  // A secured participant that has not authenticated this long after its discovery counts as
  // not authenticated (a handshake takes milliseconds, a few seconds under load).
  static constexpr int64_t kAuthTimeoutNs = 10'000'000'000;

  // One trace or log message of Cyclone (domain id, text), at `now_ns` (any monotonic clock).
  void consume(uint32_t domain, std::string_view text, int64_t now_ns);
  // The counts at `now_ns` (a pending handshake past kAuthTimeoutNs is judged first).
  SecurityReport report(int64_t now_ns);
  // Where the monitor's lines go (default: one write each to stderr).
  void set_log(std::function<void(const std::string&)> log);
  void set_active() {
    std::lock_guard<std::mutex> lk(mu_);
    active_ = true;
  }

 private:
  struct Remote {
    uint32_t domain = 0;
    bool secure = false;
    std::string process, pid;
    int64_t seen_ns = 0;
    enum class State { kPending, kAuthenticated, kRefused } state = State::kPending;
  };
  void refuse(const std::string& guid, Remote& r, const std::string& why);
  void expire(int64_t now_ns);
  void log(const std::string& line);

  std::mutex mu_;
  bool active_ = false;
  std::map<std::string, Remote> remotes_;  // by participant GUID
  std::string last_failure_;               // Cyclone's last handshake failure reason
  std::map<std::string, bool> failure_reasons_logged_;
  SecurityReport counts_;
  std::function<void(const std::string&)> log_;
};

// The process's monitor. install_security_monitor(id) routes Cyclone's trace into it, its
// lines attributed to domain `id` (Domain does so for a configuration with
// kSecurityMonitorTracing; Cyclone 0.10.2 does not say which domain a trace line is of).
SecurityMonitor& security_monitor();
void install_security_monitor(uint32_t domain);
// security_monitor().report(now) on the monotonic clock.
SecurityReport security_report();

}  // namespace hasel::dds
