// observe::LiveState: decimated, joined trace; bounded ring; per-client cursors; latest
// samples; heartbeats and staleness; counters; sequence gaps.
#include <gtest/gtest.h>

#include "hasel/dds/strings.hpp"
#include "hasel/dds/topics.hpp"
#include "hasel/observe/live_state.hpp"
#include "hasel/observe/sample_json.hpp"
#include "topic_index.hpp"

using namespace hasel;
using observe::LiveState;

namespace {

using namespace observe_test;

// One lockstep tick k (1 ms) of actuator `a`: reference, measurement, command.
void tick(LiveState& s, uint32_t a, uint64_t k, int64_t wall_ns = 0) {
  msg::Reference r{};
  r.seq = k;
  r.sample_time_ns = static_cast<int64_t>(k) * kMs;
  r.actuator_id = a;
  r.q_ref_m = 1e-3 * static_cast<double>(k);
  s.on_sample(kRef, &r, 1, wall_ns);
  msg::Measurement m{};
  m.seq = k;
  m.sample_time_ns = r.sample_time_ns;
  m.actuator_id = a;
  m.q_m = 0.9e-3 * static_cast<double>(k);
  m.v_monitor_V = 10.0 * static_cast<double>(k);
  m.i_A = 1e-6 * static_cast<double>(k);
  s.on_sample(kMeas, &m, 2, wall_ns);
  msg::VoltageCommand c{};
  c.seq = k;
  c.sample_time_ns = r.sample_time_ns;
  c.actuator_id = a;
  c.v_cmd_V = 11.0 * static_cast<double>(k);
  s.on_sample(kCmd, &c, 3, wall_ns);
}

}  // namespace

TEST(LiveState, DecimatesBySampleTimeAndJoinsTheReferenceOfTheSameTime) {
  LiveState s;  // 5 ms decimation
  for (uint64_t k = 0; k < 1000; ++k) tick(s, 0, k);
  const auto tr = s.trace(0);
  ASSERT_EQ(tr.size(), 200u);
  for (std::size_t i = 0; i < tr.size(); ++i) {
    const double k = static_cast<double>(5 * i);
    EXPECT_EQ(tr[i].t_ns, static_cast<int64_t>(5 * i) * kMs);
    EXPECT_DOUBLE_EQ(tr[i].q_ref_m, 1e-3 * k);
    EXPECT_DOUBLE_EQ(tr[i].q_m, 0.9e-3 * k);
    EXPECT_DOUBLE_EQ(tr[i].e_m, 1e-3 * k - 0.9e-3 * k);
    EXPECT_DOUBLE_EQ(tr[i].v_monitor_V, 10 * k);
    EXPECT_DOUBLE_EQ(tr[i].i_A, 1e-6 * k);
    // The command of the same sample time (computed from this measurement).
    EXPECT_DOUBLE_EQ(tr[i].v_cmd_V, 11 * k);
  }
}

TEST(LiveState, RingKeepsTheLastCapacityPointsAndCursorsSendEachPointOnce) {
  observe::LiveConfig cfg;
  cfg.decimation_s = 0;
  cfg.capacity = 10;
  LiveState s(cfg);
  LiveState::Cursor early;
  for (uint64_t k = 0; k < 4; ++k) tick(s, 0, k);
  EXPECT_EQ(s.update(early, 0)["actuators"]["0"]["points"].size(), 4u);
  for (uint64_t k = 4; k < 100; ++k) tick(s, 0, k);
  const auto tr = s.trace(0);
  ASSERT_EQ(tr.size(), 10u);
  EXPECT_EQ(tr.front().t_ns, 90 * kMs);
  EXPECT_EQ(tr.back().t_ns, 99 * kMs);
  // A client that fell behind gets what is still kept, oldest first, then only new points.
  const auto u = s.update(early, 0);
  ASSERT_EQ(u["actuators"]["0"]["points"].size(), 10u);
  EXPECT_EQ(u["actuators"]["0"]["points"][0][0].get<int64_t>(), 90 * kMs);
  EXPECT_EQ(s.update(early, 0)["actuators"]["0"]["points"].size(), 0u);
  tick(s, 0, 100);
  EXPECT_EQ(s.update(early, 0)["actuators"]["0"]["points"].size(), 1u);
  LiveState::Cursor fresh;
  EXPECT_EQ(s.update(fresh, 0)["actuators"]["0"]["points"].size(), 10u);
  EXPECT_EQ(fresh.updates, 1u);
}

TEST(LiveState, LatestSamplesPerActuatorWithExactSampleTimeText) {
  LiveState s;
  tick(s, 0, 3);
  tick(s, 2, 8);
  msg::Measurement m{};
  m.seq = 9;
  m.sample_time_ns = 1'765'432'109'876'543'211;
  m.actuator_id = 2;
  m.q_m = 4.25e-3;
  s.on_sample(kMeas, &m, 2, 0);
  LiveState::Cursor c;
  const auto u = s.update(c, 0);
  ASSERT_EQ(u["actuators"].size(), 2u);
  const auto& l2 = u["actuators"]["2"]["latest"];
  EXPECT_EQ(l2["hasel/eng/measurement"]["q_m"].get<double>(), 4.25e-3);
  EXPECT_EQ(l2["hasel/eng/measurement"]["sample_time_ns_text"], "1765432109876543211");
  EXPECT_DOUBLE_EQ(l2["hasel/eng/reference"]["q_ref_m"].get<double>(), 8e-3);
  EXPECT_DOUBLE_EQ(
      u["actuators"]["0"]["latest"]["hasel/eng/voltage_command"]["v_cmd_V"].get<double>(), 33.0);
}

TEST(LiveState, HeartbeatsShowStateAndGoStale) {
  observe::LiveConfig cfg;
  cfg.stale_after_s = 3;
  LiveState s(cfg);
  msg::Heartbeat hb{};
  dds::set_string(hb.service, "controller-0");
  hb.state = hasel_SERVICE_RUNNING;
  hb.pid = 4242;
  s.on_sample(kHb, &hb, 1, 1'000 * kMs);
  LiveState::Cursor c;
  auto u = s.update(c, 2'000 * kMs);
  ASSERT_EQ(u["services"].size(), 1u);
  EXPECT_EQ(u["services"][0]["service"], "controller-0");
  EXPECT_EQ(u["services"][0]["state"], "SERVICE_RUNNING");
  EXPECT_EQ(u["services"][0]["pid"], 4242);
  EXPECT_FALSE(u["services"][0]["stale"].get<bool>());
  u = s.update(c, 4'500 * kMs);
  EXPECT_TRUE(u["services"][0]["stale"].get<bool>());
  EXPECT_DOUBLE_EQ(u["services"][0]["age_s"].get<double>(), 3.5);
}

TEST(LiveState, CountersFromStatusSequenceGapsAndRecorderLosses) {
  LiveState s;
  msg::ControllerStatus c{};
  msg::AmplifierStatus a{};
  for (uint32_t id : {0u, 1u}) {
    c.actuator_id = a.actuator_id = id;
    c.deadline_misses = 3 + id;
    a.watchdog_trips = 1;
    s.on_sample(kCtl, &c, 10 + id, 0);
    s.on_sample(kAmp, &a, 20 + id, 0);
  }
  tick(s, 0, 0);
  tick(s, 0, 1);
  tick(s, 0, 5);  // seq 2..4 of three topics never arrived
  recording::StreamStats st;
  st.lost = 7;
  st.received = 100;
  s.set_recorder_losses({st, st}, "x.db");
  LiveState::Cursor cur;
  const auto k = s.update(cur, 0)["counters"];
  EXPECT_EQ(k["deadline_misses"], 7);
  EXPECT_EQ(k["watchdog_trips"], 2);
  EXPECT_EQ(k["observer_lost"], 9);
  EXPECT_EQ(k["recorder_lost"], 14);
  EXPECT_EQ(k["recorder_received"], 200);
  EXPECT_EQ(k["recorder_source"], "x.db");
}

TEST(LiveState, RejectsBadConfigAndTopicIndex) {
  observe::LiveConfig cfg;
  cfg.capacity = 0;
  EXPECT_THROW(LiveState{cfg}, std::invalid_argument);
  LiveState s;
  msg::Measurement m{};
  EXPECT_THROW(s.on_sample(99, &m, 0, 0), std::out_of_range);
}
