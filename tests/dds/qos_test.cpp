// QoS values, profiles, partitions and durability.
#include <gtest/gtest.h>

#include <map>
#include <thread>

#include "samples.hpp"
#include "test_support.hpp"

namespace hasel::dds::test {
namespace {

TEST(Qos, BuilderRoundTripsThroughTheCApi) {
  const Qos q = Qos()
                    .reliable(250ms)
                    .keep_last(7)
                    .transient_local()
                    .latency_budget(3ms)
                    .deadline(20ms)
                    .partitions({"sim", "shadow"})
                    .liveliness(Liveliness::kManualByTopic, 2s);
  EXPECT_EQ(Qos::from_c(q.to_c().get()), q);
  EXPECT_EQ(q.to_string(),
            "reliable(250ms) keep_last(7) transient_local latency_budget(3ms) deadline(20ms) "
            "partitions(sim,shadow) liveliness(manual_by_topic,2000ms)");
}

TEST(Qos, MergeLetsOverridesWin) {
  const Qos merged = profiles::status().merged_with(Qos().partition("rig").keep_last(4));
  ASSERT_TRUE(merged.history());
  EXPECT_EQ(merged.history()->depth, 4);
  EXPECT_EQ(merged.durability(), Durability::kTransientLocal);
  EXPECT_EQ(merged.partitions(), std::vector<std::string>{"rig"});
}

TEST(Qos, ProfileNamesRoundTrip) {
  for (Profile p : kAllProfiles) {
    EXPECT_EQ(profile_from_name(profile_name(p)), p);
  }
  EXPECT_FALSE(profile_from_name("nope"));
}

// The QoS Cyclone actually applied to writers and readers of each profile, read back with
// dds_get_qos / dds_qget_*, is what qos_profiles.hpp claims.
TEST(Qos, ProfilesAreAppliedAsClaimed) {
  auto p = participant(kQosReadBack);
  Topic<msg::Measurement> t(p);

  struct Expect {
    Profile profile;
    Reliability reliability;
    History history;
    int32_t depth;
    Durability durability;
    std::optional<Duration> latency_budget;
  };
  const Expect expected[] = {
      {Profile::kControlStream, Reliability::kBestEffort, History::kKeepLast, 1,
       Durability::kVolatile, 0ns},
      {Profile::kStatus, Reliability::kReliable, History::kKeepLast, 1, Durability::kTransientLocal,
       std::nullopt},
      {Profile::kEStop, Reliability::kReliable, History::kKeepLast, 32, Durability::kTransientLocal,
       0ns},
      {Profile::kConfig, Reliability::kReliable, History::kKeepLast, 16,
       Durability::kTransientLocal, std::nullopt},
      {Profile::kLockstep, Reliability::kReliable, History::kKeepAll, 1, Durability::kVolatile,
       0ns},
      {Profile::kEvent, Reliability::kReliable, History::kKeepAll, 1, Durability::kVolatile,
       std::nullopt},
  };
  for (const auto& e : expected) {
    SCOPED_TRACE(std::string(profile_name(e.profile)));
    DataWriter<msg::Measurement> w(p, t, qos_for(e.profile));
    DataReader<msg::Measurement> r(p, t, qos_for(e.profile));
    for (dds_entity_t h : {w.handle(), r.handle()}) {
      const Qos got = Qos::of(h);
      ASSERT_TRUE(got.reliability() && got.history() && got.durability());
      EXPECT_EQ(got.reliability()->kind, e.reliability);
      EXPECT_EQ(got.history()->kind, e.history);
      if (e.history == History::kKeepLast) {
        EXPECT_EQ(got.history()->depth, e.depth);
      }
      EXPECT_EQ(*got.durability(), e.durability);
      if (e.latency_budget) {
        EXPECT_EQ(got.latency_budget(), e.latency_budget);
      }
    }
    // Raw C getters too, so a bug shared by to_c() and from_c() cannot hide.
    UniqueQos raw(dds_create_qos());
    ASSERT_EQ(dds_get_qos(w.handle(), raw.get()), DDS_RETCODE_OK);
    dds_reliability_kind_t rk;
    ASSERT_TRUE(dds_qget_reliability(raw.get(), &rk, nullptr));
    EXPECT_EQ(rk, e.reliability == Reliability::kReliable ? DDS_RELIABILITY_RELIABLE
                                                          : DDS_RELIABILITY_BEST_EFFORT);
  }
  // The lockstep writer may block up to 1 s on a full history.
  DataWriter<msg::Measurement> lw(p, t, profiles::lockstep());
  EXPECT_EQ(Qos::of(lw.handle()).reliability()->max_blocking_time, 1s);
}

// A recorder must match writers of every profile: the generic recorder reader, and the
// per-profile mirror (which keeps the writer's reliability/durability).
TEST(Qos, RecorderReadersMatchEveryProfile) {
  auto p = participant(kQosReadBack);
  for (Profile pr : kAllProfiles) {
    SCOPED_TRACE(std::string(profile_name(pr)));
    Topic<msg::Measurement> t(p, "test/recorder/" + std::string(profile_name(pr)));
    DataWriter<msg::Measurement> w(p, t, qos_for(pr));
    DataReader<msg::Measurement> generic(p, t, profiles::recorder_reader());
    DataReader<msg::Measurement> mirror(p, t, recorder_reader_qos(pr));
    EXPECT_TRUE(w.wait_for_readers(2, 5s));
    w.write(make_sample<msg::Measurement>(1));
    EXPECT_EQ(take_n(p, generic, 1).size(), 1u);
    EXPECT_EQ(take_n(p, mirror, 1).size(), 1u);
  }
}

TEST(Partition, SimWriterIsNotSeenByRigReader) {
  auto pub = participant(kPartitionIsolation);
  auto sub = participant(kPartitionIsolation);
  Topic<msg::AdcFrame> pt(pub), st(sub);
  DataWriter<msg::AdcFrame> sim_writer(pub, pt, topic_qos<msg::AdcFrame>(partitions::kSim));
  DataReader<msg::AdcFrame> rig_reader(sub, st, topic_qos<msg::AdcFrame>(partitions::kRig));
  DataReader<msg::AdcFrame> sim_reader(sub, st, topic_qos<msg::AdcFrame>(partitions::kSim));

  // The partition sits on the implicit publisher/subscriber.
  EXPECT_EQ(Qos::of(dds_get_parent(sim_writer.handle())).partitions(),
            std::vector<std::string>{"sim"});
  EXPECT_EQ(Qos::of(dds_get_parent(rig_reader.handle())).partitions(),
            std::vector<std::string>{"rig"});

  ASSERT_TRUE(sim_writer.wait_for_readers(1, 5s));
  const auto frame = make_sample<msg::AdcFrame>(1);
  sim_writer.write(frame);
  ASSERT_EQ(take_n(sub, sim_reader, 1).size(), 1u);
  EXPECT_EQ(sim_writer.matched_readers(), 1u) << "only the sim reader may match";
  EXPECT_EQ(rig_reader.matched_writers(), 0u);
  EXPECT_TRUE(rig_reader.take().empty());
}

TEST(Partition, ExplicitPublisherAndSubscriberCarryThePartition) {
  auto p = participant(kPublisherPartition);
  Publisher shadow_pub(p, Qos().partition(std::string(partitions::kShadow)));
  Subscriber shadow_sub(p, Qos().partition(std::string(partitions::kShadow)));
  Subscriber sim_sub(p, Qos().partition(std::string(partitions::kSim)));
  Topic<msg::SimTruth> t(p);
  DataWriter<msg::SimTruth> w(shadow_pub, t);
  DataReader<msg::SimTruth> shadow_r(shadow_sub, t);
  DataReader<msg::SimTruth> sim_r(sim_sub, t);
  ASSERT_TRUE(w.wait_for_readers(1, 5s));
  w.write(make_sample<msg::SimTruth>(2));
  EXPECT_EQ(take_n(p, shadow_r, 1).size(), 1u);
  EXPECT_EQ(w.matched_readers(), 1u);
  EXPECT_TRUE(sim_r.take().empty());
}

TEST(Partition, TopicQosPartitionsOnlyDeploymentLayers) {
  EXPECT_EQ(topic_qos<msg::DacCommand>("rig").partitions(), std::vector<std::string>{"rig"});
  EXPECT_EQ(topic_qos<msg::ClockTick>("sim").partitions(), std::vector<std::string>{"sim"});
  EXPECT_FALSE(topic_qos<msg::Measurement>("rig").partitions());
  EXPECT_FALSE(topic_qos<msg::DacCommand>().partitions());
}

// A status published before a reader exists reaches the reader when it joins, and only the
// latest per instance (keep-last 1).
TEST(TransientLocal, LateJoiningReaderGetsLatestStatus) {
  auto pub = participant(kTransientLocalLateJoiner);
  Topic<msg::ControllerStatus> pt(pub);
  DataWriter<msg::ControllerStatus> writer(pub, pt);
  for (uint32_t seq = 1; seq <= 3; ++seq) {
    auto s = make_sample<msg::ControllerStatus>(4);
    s.seq = seq;
    writer.write(s);
  }
  auto s5 = make_sample<msg::ControllerStatus>(5);
  writer.write(s5);

  auto sub = participant(kTransientLocalLateJoiner);
  Topic<msg::ControllerStatus> st(sub);
  DataReader<msg::ControllerStatus> late(sub, st);
  auto got = take_n(sub, late, 2);
  ASSERT_EQ(got.size(), 2u);
  std::map<uint32_t, uint64_t> seq_by_actuator;
  for (const auto& g : got) seq_by_actuator[g.actuator_id] = g.seq;
  EXPECT_EQ(seq_by_actuator[4], 3u);
  EXPECT_EQ(seq_by_actuator[5], s5.seq);

  // A volatile (control stream) reader joining late gets nothing.
  Topic<msg::Measurement> mt(pub);
  DataWriter<msg::Measurement> mw(pub, mt);
  mw.write(make_sample<msg::Measurement>(1));
  Topic<msg::Measurement> smt(sub);
  DataReader<msg::Measurement> mr(sub, smt);
  std::this_thread::sleep_for(100ms);
  EXPECT_TRUE(mr.take().empty());
}

}  // namespace
}  // namespace hasel::dds::test
