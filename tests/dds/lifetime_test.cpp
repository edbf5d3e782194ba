// Errors as exceptions, move semantics, deletion order, the domain registry and the
// loopback-only configuration.
#include <gtest/gtest.h>

#include <cstdio>
#include <fstream>
#include <sstream>
#include <string>

#include "samples.hpp"
#include "test_support.hpp"

namespace hasel::dds::test {
namespace {

TEST(Errors, InvalidDomainIdThrowsWithCycloneMessage) {
  // 300 maps to UDP ports beyond 65535: Cyclone refuses to create the domain.
  try {
    auto p = participant(300);
    FAIL() << "expected an exception";
  } catch (const Error& e) {
    EXPECT_LT(e.code(), 0);
    EXPECT_EQ(e.call(), "dds_create_domain");
    EXPECT_EQ(e.cyclone_message(), dds_strretcode(e.code()));
    EXPECT_NE(std::string(e.what()).find(dds_strretcode(e.code())), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("domain 300"), std::string::npos) << e.what();
  }
}

TEST(Errors, UseAfterParentDeletionThrowsBadHandle) {
  auto p = participant(kErrorBadHandle);
  Topic<msg::DacCommand> t(p);
  DataWriter<msg::DacCommand> w(p, t);
  w.write(make_sample<msg::DacCommand>(1));
  p.reset();  // deletes topic and writer inside Cyclone; the C++ wrappers remain
  try {
    w.write(make_sample<msg::DacCommand>(1));
    FAIL() << "expected an exception";
  } catch (const Error& e) {
    EXPECT_EQ(e.call(), "dds_write");
    EXPECT_EQ(e.code(), DDS_RETCODE_BAD_PARAMETER) << e.what();
    EXPECT_NE(std::string(e.what()).find(dds_strretcode(e.code())), std::string::npos);
    EXPECT_NE(std::string(e.what()).find(topic_names::kDacCommand), std::string::npos);
  }
  // Creating from a dead parent fails the same way, with the call named.
  EXPECT_THROW(
      {
        try {
          DataReader<msg::DacCommand> r(p, t);
        } catch (const Error& e) {
          EXPECT_EQ(e.call(), "dds_create_reader");
          throw;
        }
      },
      Error);
  // Error is a std::runtime_error, so generic handlers catch it.
  EXPECT_THROW(check(DDS_RETCODE_TIMEOUT, "dds_waitset_wait"), std::runtime_error);
  EXPECT_EQ(check(5, "dds_take"), 5);
}

TEST(Errors, BadLoopbackOptionsAreRejected) {
  LoopbackOptions o;
  o.tag = "bad tag<>";
  EXPECT_THROW(loopback_config_xml(o), Error);
  o.tag = "${HOME}";
  EXPECT_THROW(loopback_config_xml(o), Error);
  o.tag = "ok-tag_1.2";
  o.max_participant_index = 500;
  EXPECT_THROW(loopback_config_xml(o), Error);
}

TEST(Move, MovedEntitiesAreDeletedExactlyOnce) {
  auto p = participant(kMoveSemantics);
  Topic<msg::Reference> t(p);
  DataReader<msg::Reference> r(p, t);

  DataWriter<msg::Reference> w1(p, t);
  const dds_entity_t h1 = w1.handle();
  DataWriter<msg::Reference> w2(std::move(w1));
  EXPECT_EQ(w1.handle(), 0);  // NOLINT(bugprone-use-after-move): checking the moved-from state
  EXPECT_FALSE(static_cast<bool>(w1));
  EXPECT_EQ(w2.handle(), h1);
  ASSERT_TRUE(w2.wait_for_readers(1, 5s));
  w2.write(make_sample<msg::Reference>(1));
  EXPECT_EQ(take_n(p, r, 1).size(), 1u);

  // Move assignment deletes the target's previous entity, then owns the source's.
  DataWriter<msg::Reference> w3(p, t);
  const dds_entity_t h3 = w3.handle();
  w3 = std::move(w2);
  EXPECT_EQ(w3.handle(), h1);
  EXPECT_LT(dds_get_parent(h3), 0) << "previous writer of w3 must be deleted";
  EXPECT_GE(dds_get_parent(h1), 0) << "moved writer must still exist";
  w3.write(make_sample<msg::Reference>(2));

  { DataWriter<msg::Reference> w4(std::move(w3)); }  // only w4 deletes h1
  EXPECT_LT(dds_get_parent(h1), 0);

  // Move into containers (reallocation moves every element).
  std::vector<DataWriter<msg::Reference>> many;
  for (int i = 0; i < 10; ++i) many.emplace_back(p, t);
  for (auto& w : many) EXPECT_GE(dds_get_parent(w.handle()), 0);
  std::vector<dds_entity_t> handles;
  for (auto& w : many) handles.push_back(w.handle());
  many.clear();
  for (dds_entity_t h : handles) EXPECT_LT(dds_get_parent(h), 0);

  // The participant itself moves too; children stay usable.
  DataWriter<msg::Reference> w5(p, t);
  DomainParticipant moved = std::move(p);
  EXPECT_EQ(p.handle(), 0);  // NOLINT(bugprone-use-after-move)
  w5.write(make_sample<msg::Reference>(3));
  EXPECT_GE(dds_get_parent(w5.handle()), 0);
}

TEST(Lifetime, ParticipantDeletedBeforeItsChildren) {
  dds_entity_t writer_handle = 0;
  dds_entity_t participant_handle = 0;
  {
    auto p = std::make_unique<DomainParticipant>(participant(kParticipantFirst));
    participant_handle = p->handle();
    auto t = std::make_unique<Topic<msg::EStop>>(*p);
    auto w = std::make_unique<DataWriter<msg::EStop>>(*p, *t);
    auto ws = std::make_unique<WaitSet>(*p);
    auto g = std::make_unique<GuardCondition>(*p);
    ws->attach(*g);
    writer_handle = w->handle();
    p.reset();  // Cyclone deletes every child here
    EXPECT_LT(dds_get_parent(writer_handle), 0);
    EXPECT_THROW(g->trigger(), Error);
    // The wrappers' destructors now run after their entities are gone; they must not
    // touch the dead handles (or crash).
  }
  EXPECT_LT(dds_get_parent(participant_handle), 0);

  // The domain registry let go of the domain: a new participant gets a fresh one.
  auto again = participant(kParticipantFirst);
  EXPECT_GE(again.handle(), 0);
}

TEST(Domain, RegistrySharesOneDomainPerIdAndRejectsOtherConfigs) {
  auto a = participant(kDomainRegistry);
  auto b = participant(kDomainRegistry);
  ASSERT_TRUE(a.domain());
  EXPECT_EQ(a.domain(), b.domain());
  EXPECT_EQ(a.domain_id(), kDomainRegistry);

  LoopbackOptions other = test_options();
  other.max_participant_index = 12;
  try {
    make_loopback_participant(kDomainRegistry, other);
    FAIL() << "expected an exception";
  } catch (const Error& e) {
    EXPECT_EQ(e.code(), DDS_RETCODE_PRECONDITION_NOT_MET);
    EXPECT_NE(std::string(e.what()).find("different configuration"), std::string::npos);
  }
}

// The loopback configuration selects only `lo`, and every address Cyclone adds for
// discovery is 127.0.0.1 (read from Cyclone's own trace).
TEST(Loopback, TraceShowsOnlyLoopbackInUse) {
  const std::string trace =
      testing::TempDir() + "hasel_dds_trace_" + std::to_string(::getpid()) + ".log";
  LoopbackOptions o = test_options();
  o.trace_file = trace;
  o.trace_verbosity = "fine";
  {
    auto p = make_loopback_participant(kTraceLoopbackOnly, o);
    Topic<msg::Heartbeat> t(p);
    DataWriter<msg::Heartbeat> w(p, t);
    w.write(make_sample<msg::Heartbeat>(1));
  }
  std::ifstream in(trace);
  ASSERT_TRUE(in) << trace;
  std::string line;
  int selected = 0, peers = 0;
  while (std::getline(in, line)) {
    if (auto pos = line.find("selected interfaces: "); pos != std::string::npos) {
      ++selected;
      const std::string rest = line.substr(pos + 21);
      EXPECT_EQ(rest.rfind("lo ", 0), 0u) << line;
      EXPECT_EQ(rest.find(')'), rest.size() - 1) << "more than one interface: " << line;
    }
    if (line.find("ownip: ") != std::string::npos) {
      EXPECT_NE(line.find("udp/127.0.0.1"), std::string::npos) << line;
    }
    if (auto pos = line.find("add_peer_addresses: add "); pos != std::string::npos) {
      ++peers;
      EXPECT_EQ(line.find("udp/", pos + 24), line.find("udp/127.0.0.1:", pos + 24)) << line;
    }
  }
  EXPECT_EQ(selected, 1);
  EXPECT_GE(peers, 1);
  std::remove(trace.c_str());
}

TEST(Loopback, ConfigXmlNamesLoopbackAndRaisesParticipantIndex) {
  LoopbackOptions o;
  o.tag = "abc";
  o.max_participant_index = 40;
  const std::string xml = loopback_config_xml(o);
  EXPECT_NE(xml.find("<NetworkInterface name=\"lo\"/>"), std::string::npos);
  EXPECT_NE(xml.find("<AllowMulticast>false</AllowMulticast>"), std::string::npos);
  EXPECT_NE(xml.find("<ParticipantIndex>auto</ParticipantIndex>"), std::string::npos);
  EXPECT_NE(xml.find("<MaxAutoParticipantIndex>40</MaxAutoParticipantIndex>"), std::string::npos);
  EXPECT_NE(xml.find("<Peer Address=\"127.0.0.1\"/>"), std::string::npos);
  EXPECT_NE(xml.find("<Tag>abc</Tag>"), std::string::npos);
  EXPECT_EQ(xml.find("ExternalDomainId"), std::string::npos);
}

TEST(Strings, BoundedStringHelpers) {
  char buf[8];
  set_string(buf, "1234567");
  EXPECT_EQ(get_string(buf), "1234567");
  EXPECT_THROW(set_string(buf, "12345678"), std::length_error);
  EXPECT_FALSE(set_string_truncated(buf, "abcdefghij"));
  EXPECT_EQ(get_string(buf), "abcdefg");
  EXPECT_TRUE(set_string_truncated(buf, "xy"));
  EXPECT_EQ(get_string(buf), "xy");
}

}  // namespace
}  // namespace hasel::dds::test
