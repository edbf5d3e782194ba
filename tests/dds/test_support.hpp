// Shared helpers of the hasel_dds tests.
//
// Domain ids: this suite owns 100-149 (see README.md in this folder for the per-test map).
// Every test uses its own id AND a per-process Discovery/Tag, so tests run in parallel (ctest
// -j) and concurrent runs from other build trees on the same host never discover each other.
#pragma once

#include <gtest/gtest.h>
#include <unistd.h>

#include <chrono>
#include <string>
#include <vector>

#include "hasel/dds/dds.hpp"

namespace hasel::dds::test {

using namespace std::chrono_literals;

// Domain ids of this suite, one per test (or per typed-test instance).
enum DomainIds : dds_domainid_t {
  kRoundTripFirst = 100,  // 100..113: RoundTrip/<n>, n = index in kAllTopics
  kKeyedInstances = 114,
  kQosReadBack = 115,
  kPartitionIsolation = 116,
  kTransientLocalLateJoiner = 117,
  kWaitSetData = 118,
  kWaitSetGuard = 119,
  kWaitSetTimeout = 120,
  kErrorBadHandle = 121,
  kMoveSemantics = 122,
  kParticipantFirst = 123,
  kCrossInstanceA = 124,  // 124 and 125 share wire domain 124 (ExternalDomainId)
  kCrossInstanceB = 125,
  kTraceLoopbackOnly = 126,
  kDomainRegistry = 127,
  kDispose = 128,
  kPublisherPartition = 129,
  kTopicRegistry = 130,
  kListenerData = 131,
  kLoanSizes = 132,
  kLastReserved = 149,
};

inline LoopbackOptions test_options() {
  LoopbackOptions o;
  o.tag = "hasel-dds-test-" + std::to_string(::getpid());
  return o;
}

inline DomainParticipant participant(dds_domainid_t id) {
  return make_loopback_participant(id, test_options());
}

// Waits on a ReadCondition until `count` valid samples were taken or `timeout` passed.
template <typename T>
std::vector<T> take_n(const DomainParticipant& p, DataReader<T>& reader, size_t count,
                      Duration timeout = 5s) {
  WaitSet ws(p);
  ReadCondition rc(reader);
  ws.attach(rc);
  std::vector<T> got;
  const auto deadline = std::chrono::steady_clock::now() + timeout;
  while (got.size() < count) {
    const auto now = std::chrono::steady_clock::now();
    if (now >= deadline) break;
    ws.wait(std::chrono::duration_cast<Duration>(deadline - now));
    for (auto& s : reader.take()) got.push_back(s);
  }
  return got;
}

}  // namespace hasel::dds::test
