// Round trip of every topic type, keyed instances, dispose notifications, and the loopback
// configuration actually carrying traffic between two Cyclone instances.
#include <gtest/gtest.h>

#include <set>
#include <string>
#include <thread>

#include "samples.hpp"
#include "test_support.hpp"

namespace hasel::dds::test {
namespace {

template <typename T>
class RoundTrip : public ::testing::Test {};

using AllTopicTypes =
    ::testing::Types<msg::DacCommand, msg::AdcFrame, msg::Reference, msg::Measurement,
                     msg::VoltageCommand, msg::ControllerStatus, msg::AmplifierStatus,
                     msg::LoadEvent, msg::SimTruth, msg::ClockTick, msg::CycleDone, msg::Heartbeat,
                     msg::EStop, msg::RunConfig>;
TYPED_TEST_SUITE(RoundTrip, AllTopicTypes);

// Writer and reader on two participants, with the topic's own profile.
TYPED_TEST(RoundTrip, WriteThenTakeGivesEqualSample) {
  using T = TypeParam;
  const dds_domainid_t id = kRoundTripFirst + static_cast<dds_domainid_t>(topic_index<T>());
  ASSERT_LT(id, kKeyedInstances);
  auto pub = participant(id);
  auto sub = participant(id);
  Topic<T> pub_topic(pub);
  Topic<T> sub_topic(sub);
  DataWriter<T> writer(pub, pub_topic);
  DataReader<T> reader(sub, sub_topic);
  ASSERT_TRUE(writer.wait_for_readers(1, 5s));
  ASSERT_TRUE(reader.wait_for_writers(1, 5s));

  const T sent = make_sample<T>(7);
  writer.write(sent);
  auto got = take_n(sub, reader, 1);
  ASSERT_EQ(got.size(), 1u) << TopicTraits<T>::name;
  EXPECT_EQ(fields(got[0]), fields(sent)) << TopicTraits<T>::name;
  EXPECT_TRUE(reader.take().empty()) << "take() must drain the cache";
}

TEST(KeyedInstances, TwoActuatorsAreKeptApart) {
  auto pub = participant(kKeyedInstances);
  auto sub = participant(kKeyedInstances);
  Topic<msg::Measurement> pt(pub), st(sub);
  DataWriter<msg::Measurement> writer(pub, pt);  // control_stream: keep-last 1 per instance
  DataReader<msg::Measurement> reader(sub, st);
  ASSERT_TRUE(writer.wait_for_readers(1, 5s));

  // Two samples per actuator: with keep-last-1 the reader keeps the newest of EACH instance,
  // so actuator 2's samples must not displace actuator 1's.
  for (uint32_t seq : {1u, 2u}) {
    for (uint32_t actuator : {1u, 2u}) {
      auto m = make_sample<msg::Measurement>(actuator);
      m.seq = seq;
      writer.write(m);
    }
  }
  // Wait until the newest sample of both instances is there, then inspect the cache.
  const auto deadline = std::chrono::steady_clock::now() + 5s;
  std::vector<msg::Measurement> cache;
  while (std::chrono::steady_clock::now() < deadline) {
    cache = reader.read();
    std::set<uint32_t> newest;
    for (const auto& m : cache) {
      if (m.seq == 2) newest.insert(m.actuator_id);
    }
    if (newest.size() == 2) break;
    std::this_thread::sleep_for(5ms);
  }
  ASSERT_EQ(cache.size(), 2u);
  std::set<uint32_t> actuators;
  for (const auto& m : cache) {
    actuators.insert(m.actuator_id);
    EXPECT_EQ(m.seq, 2u);
    EXPECT_EQ(fields(m), [&] {
      auto e = make_sample<msg::Measurement>(m.actuator_id);
      e.seq = 2;
      return fields(e);
    }());
  }
  EXPECT_EQ(actuators, (std::set<uint32_t>{1, 2}));
}

TEST(KeyedInstances, DisposeIsDeliveredAsInvalidSample) {
  auto pub = participant(kDispose);
  auto sub = participant(kDispose);
  Topic<msg::AmplifierStatus> pt(pub), st(sub);
  DataWriter<msg::AmplifierStatus> writer(pub, pt);
  DataReader<msg::AmplifierStatus> reader(sub, st);
  ASSERT_TRUE(writer.wait_for_readers(1, 5s));
  const auto s = make_sample<msg::AmplifierStatus>(3);
  writer.write(s);
  ASSERT_EQ(take_n(sub, reader, 1).size(), 1u);

  writer.dispose(s);
  std::vector<Sample<msg::AmplifierStatus>> got;
  const auto deadline = std::chrono::steady_clock::now() + 5s;
  while (got.empty() && std::chrono::steady_clock::now() < deadline) {
    got = reader.take_with_info();
    std::this_thread::sleep_for(2ms);
  }
  ASSERT_EQ(got.size(), 1u);
  EXPECT_FALSE(got[0].info.valid_data);
  EXPECT_EQ(got[0].info.instance_state, InstanceState::kDisposed);
  EXPECT_EQ(got[0].data.actuator_id, 3u);  // key fields are set on invalid samples
}

// Two local domain ids of ONE process mapped onto the same wire domain: their participants
// are separate Cyclone instances and can only meet through the loopback network, exactly as
// two service processes would. Proves the loopback XML (interface, unicast peers,
// participant index) is enough for discovery and for fragmented samples.
// Cyclone keeps one loan per reader, sized to the largest take or read ever asked of it, and
// fills that many sample pointers: takes and reads of fewer samples after a full batch on the
// same reader must neither overrun nor lose samples (a 1-sample take after a full batch
// crashed when the pointer array was sized to the call's own count).
TEST(Loans, SmallerTakesAfterAFullBatchOnTheSameReader) {
  using T = msg::Measurement;
  auto p = participant(kLoanSizes);
  Topic<T> topic(p);
  DataWriter<T> writer(p, topic);
  DataReader<T> reader(p, topic);
  ASSERT_TRUE(writer.wait_for_readers(1, 5s));
  const size_t batch = DataReader<T>::kBatch;
  const size_t extra = 12;
  for (uint32_t a = 0; a < batch + extra; ++a) {  // keep-last 1 per instance: one sample each
    T s = make_sample<T>(static_cast<int>(a));
    s.actuator_id = a;
    writer.write(s);
  }
  const auto deadline = std::chrono::steady_clock::now() + 5s;
  while (reader.read_with_info(batch).size() < batch && std::chrono::steady_clock::now() < deadline)
    std::this_thread::sleep_for(10ms);
  std::set<uint32_t> seen;
  for (const auto& s : reader.take(batch)) seen.insert(s.actuator_id);
  ASSERT_EQ(seen.size(), batch);
  EXPECT_EQ(reader.read_with_info(2).size(), 2u);  // a smaller read after the full batch
  for (size_t k = 0; k < extra; ++k) {
    const auto one = reader.take(1);
    ASSERT_EQ(one.size(), 1u) << "take " << k;
    seen.insert(one[0].actuator_id);
  }
  EXPECT_EQ(seen.size(), batch + extra);
  EXPECT_TRUE(reader.take(1).empty());
}

TEST(Loopback, TwoCycloneInstancesTalkOverLoopback) {
  LoopbackOptions o = test_options();
  o.external_domain_id = kCrossInstanceA;
  auto a = make_loopback_participant(kCrossInstanceA, o);
  auto b = make_loopback_participant(kCrossInstanceB, o);
  ASSERT_NE(a.domain(), b.domain());

  Topic<msg::RunConfig> at(a), bt(b);
  DataWriter<msg::RunConfig> writer(a, at);
  DataReader<msg::RunConfig> reader(b, bt);
  ASSERT_TRUE(writer.wait_for_readers(1, 10s)) << "no discovery over loopback";
  ASSERT_TRUE(reader.wait_for_writers(1, 10s));

  const auto sent = make_sample<msg::RunConfig>(5);  // ~64 KiB: several UDP fragments
  writer.write(sent);
  auto got = take_n(b, reader, 1, 10s);
  ASSERT_EQ(got.size(), 1u);
  EXPECT_EQ(fields(got[0]), fields(sent));

  Topic<msg::Measurement> amt(a), bmt(b);
  DataWriter<msg::Measurement> mwriter(b, bmt);  // other direction, best-effort
  DataReader<msg::Measurement> mreader(a, amt);
  // Discovery is asymmetric: the writer may match before the reader knows the writer, and a
  // best-effort sample arriving then is dropped. So wait for both sides.
  ASSERT_TRUE(mwriter.wait_for_readers(1, 10s));
  ASSERT_TRUE(mreader.wait_for_writers(1, 10s));
  const auto m = make_sample<msg::Measurement>(9);
  mwriter.write(m);
  auto mgot = take_n(a, mreader, 1, 10s);
  ASSERT_EQ(mgot.size(), 1u);
  EXPECT_EQ(fields(mgot[0]), fields(m));
}

TEST(Topics, NamesAreUniqueAndEveryTopicCanBeCreated) {
  std::set<std::string_view> names;
  for (const auto& t : kAllTopics) {
    EXPECT_TRUE(names.insert(t.name).second) << "duplicate topic name " << t.name;
    EXPECT_NE(t.descriptor, nullptr);
  }
  EXPECT_EQ(names.size(), 14u);
  auto p = participant(kTopicRegistry);
  for (const auto& t : kAllTopics) {
    dds_entity_t topic =
        dds_create_topic(p.handle(), t.descriptor, std::string(t.name).c_str(), nullptr, nullptr);
    EXPECT_GT(topic, 0) << t.name << ": " << dds_strretcode(topic);
  }
}

}  // namespace
}  // namespace hasel::dds::test
