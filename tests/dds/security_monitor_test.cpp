// dds::SecurityMonitor on Cyclone 0.10's own trace lines (captured from a secured participant
// with the discovery category while an open participant and one with a self-signed
// certificate joined its domain). No DDS traffic: the parser alone; the same monitor in a
// service against real rogues is in tests/integration/test_security.cpp.
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "hasel/dds/security.hpp"

using hasel::dds::SecurityMonitor;

namespace {

constexpr int64_t kS = 1'000'000'000;

const char* const kOpenNew =
    "SPDP ST0 11071fb:ff91b117:8f08a6af:1c1 bes fc3f NEW "
    "(0x00000000-0x0000002c-0x00000000-0x00000000-0x00000000 vm/0.10.2/Linux/Linux) (data "
    "udp/127.0.0.1:19163@1 meta udp/127.0.0.1:19162@1) "
    "QOS={property_list={1:\"__ProcessName\":\"rogue\",1:\"__Pid\":\"11424\",1:\"__Hostname\":"
    "\"vm\"}:{}}\n";
const char* const kSecureNew =
    "SPDP ST0 e462ac1b:589a413b:fd2bb047:1c1 bes ffffc3f (secure) NEW "
    "(0x00000000-0x0000002c-0x00000000-0x00000000-0x00000000 vm/0.10.2/Linux/Linux) (data "
    "udp/127.0.0.1:19163@1 meta udp/127.0.0.1:19162@1) "
    "QOS={property_list={1:\"__ProcessName\":\"selfsigned\",1:\"__Pid\":\"777\"}:{}}\n";
const char* const kSecureGone =
    "SPDP ST3 e462ac1b:589a413b:fd2bb047:1c1ddsi_delete_proxy_participant_by_guid(e462ac1b:"
    "589a413b:fd2bb047:1c1) - deleting\n";
const char* const kFailure =
    "Begin handshake reply failed: Certificate not valid: error: unable to get local issuer "
    "certificate; subject: /O=hasel-rig/CN=controller(code: 200)\n";

struct Logged {
  std::vector<std::string> lines;
  explicit Logged(SecurityMonitor& m) {
    m.set_log([this](const std::string& l) { lines.push_back(l); });
  }
};

}  // namespace

TEST(SecurityMonitor, AnOpenParticipantIsRefusedAndNamed) {
  SecurityMonitor m;
  Logged log(m);
  m.consume(47, kOpenNew, 0);
  m.consume(47, "SPDP ST0 11071fb:ff91b117:8f08a6af:1c1 (known) L(:1c1 34988.407808)", kS);
  const auto r = m.report(2 * kS);
  EXPECT_TRUE(r.active);
  EXPECT_EQ(r.unauthenticated, 1u);
  EXPECT_EQ(r.refused_participants(), 1u);
  ASSERT_EQ(log.lines.size(), 1u);
  EXPECT_EQ(log.lines[0],
            "DDS Security: refused participant 11071fb:ff91b117:8f08a6af:1c1 (process rogue, pid "
            "11424, domain 47): no DDS Security (unauthenticated)");
}

TEST(SecurityMonitor, AnAuthenticatedPeerIsNotReported) {
  SecurityMonitor m;
  Logged log(m);
  m.consume(47, kSecureNew, 0);
  m.consume(47,
            "handshake (lguid=a27dfa1d:9b480a17:5bd35db5:1c1 "
            "rguid=e462ac1b:589a413b:fd2bb047:1c1) succeeded",
            kS / 10);
  const auto r = m.report(60 * kS);
  EXPECT_EQ(r.participants_seen, 1u);
  EXPECT_EQ(r.authenticated, 1u);
  EXPECT_EQ(r.refused_participants(), 0u);
  EXPECT_TRUE(log.lines.empty());
}

TEST(SecurityMonitor, AFailedHandshakeNamesTheReasonAndTheParticipantThatLeft) {
  SecurityMonitor m;
  Logged log(m);
  m.consume(47, kSecureNew, 0);
  m.consume(47, kFailure, kS / 100);
  m.consume(47, kFailure, kS);  // Cyclone's retry: counted, logged once
  m.consume(47, kSecureGone, 2 * kS);
  const auto r = m.report(3 * kS);
  EXPECT_EQ(r.handshake_failures, 2u);
  EXPECT_EQ(r.not_authenticated, 1u);
  ASSERT_EQ(log.lines.size(), 2u);
  EXPECT_NE(log.lines[0].find("handshake failed: Certificate not valid"), std::string::npos)
      << log.lines[0];
  EXPECT_NE(log.lines[1].find("participant e462ac1b:589a413b:fd2bb047:1c1 (process selfsigned, "
                              "pid 777, domain 47) not authenticated: left without completing "
                              "the handshake"),
            std::string::npos)
      << log.lines[1];
}

TEST(SecurityMonitor, AHandshakeThatNeverCompletesCountsAfterTheTimeout) {
  SecurityMonitor m;
  Logged log(m);
  m.consume(47, kSecureNew, 0);
  EXPECT_EQ(m.report(SecurityMonitor::kAuthTimeoutNs - kS).not_authenticated, 0u);
  const auto r = m.report(SecurityMonitor::kAuthTimeoutNs + kS);
  EXPECT_EQ(r.not_authenticated, 1u);
  ASSERT_EQ(log.lines.size(), 1u);
  EXPECT_NE(log.lines[0].find("no handshake completed within 10 s"), std::string::npos);
  // Judged once: a later departure adds nothing.
  m.consume(47, kSecureGone, SecurityMonitor::kAuthTimeoutNs + 2 * kS);
  EXPECT_EQ(m.report(SecurityMonitor::kAuthTimeoutNs + 3 * kS).not_authenticated, 1u);
}

TEST(SecurityMonitor, RefusedEndpointsAreCounted) {
  SecurityMonitor m;
  Logged log(m);
  m.consume(47, "Access control does not allow remote writer a:b:c:102 on topic hasel/x", 0);
  EXPECT_EQ(m.report(kS).refused_endpoints, 1u);
  EXPECT_FALSE(SecurityMonitor().report(0).active);
}
