// observe::ObservationBuilder (the recorder's decimated Observation topic) and LiveState fed by
// it: the same trace and latest values as from the rig topics themselves, at the configured
// rate per actuator, full batches at once, every point exactly once and in order.
#include <gtest/gtest.h>

#include <cstring>
#include <limits>
#include <map>
#include <vector>

#include "hasel/dds/strings.hpp"
#include "hasel/dds/topics.hpp"
#include "hasel/observe/live_state.hpp"
#include "hasel/observe/observation.hpp"
#include "hasel/observe/sample_json.hpp"
#include "topic_index.hpp"

using namespace hasel;
using observe::LiveState;
using observe::ObservationBuilder;

namespace {

using namespace observe_test;

// The samples of lockstep tick k (1 ms) of actuator `a`, in the order a reader may get them:
// reference, measurement, command, controller status; an amplifier status every 10 ticks.
struct Tick {
  msg::Reference r{};
  msg::Measurement m{};
  msg::VoltageCommand c{};
  msg::ControllerStatus s{};
  msg::AmplifierStatus amp{};
};

Tick make_tick(uint32_t a, uint64_t k) {
  Tick t;
  const auto kd = static_cast<double>(k);
  const int64_t ts = static_cast<int64_t>(k) * kMs;
  t.r.seq = t.m.seq = t.c.seq = t.s.seq = k;
  t.r.sample_time_ns = t.m.sample_time_ns = t.c.sample_time_ns = t.s.sample_time_ns = ts;
  t.r.actuator_id = t.m.actuator_id = t.c.actuator_id = t.s.actuator_id = t.amp.actuator_id = a;
  t.r.q_ref_m = 1e-3 * kd + a;
  t.m.q_m = 0.9e-3 * kd + a;
  t.m.v_monitor_V = 10.0 * kd;
  t.m.i_A = 1e-6 * kd;
  t.c.v_cmd_V = 11.0 * kd;
  t.s.error_m = t.r.q_ref_m - t.m.q_m;
  t.s.deadline_misses = k / 100;
  t.amp.seq = k / 10;
  t.amp.sample_time_ns = ts;
  t.amp.state = hasel_AMPLIFIER_ACTIVE;
  t.amp.output_V = 10.5 * kd;
  dds::set_string(t.amp.reason, "running");
  return t;
}

template <typename Fn>
void feed(const Tick& t, uint64_t k, Fn&& fn) {
  fn(kRef, &t.r);
  fn(kMeas, &t.m);
  fn(kCmd, &t.c);
  fn(kCtl, &t.s);
  if (k % 10 == 0) fn(kAmp, &t.amp);
}

std::vector<msg::Observation> take(ObservationBuilder& b, int64_t now_ns, bool all = false) {
  std::vector<msg::Observation> out;
  b.take_due(
      now_ns, [&](const msg::Observation& o) { out.push_back(o); }, all);
  return out;
}

template <typename T>
bool same_bytes(const T& a, const T& b) {
  return std::memcmp(&a, &b, sizeof a) == 0;
}

}  // namespace

// Real-time pace: one tick per ms of wall time, take_due after each. 40 Hz per actuator, each
// Observation with the 5 points (5 ms decimation) made since the previous one.
TEST(ObservationBuilder, PublishesAtTheRatePerActuatorWithThePointsInOrder) {
  ObservationBuilder b;  // 5 ms, 40 Hz
  std::vector<msg::Observation> got;
  for (uint64_t k = 0; k < 1000; ++k) {
    for (uint32_t a : {0u, 3u})
      feed(make_tick(a, k), k, [&](std::size_t t, const void* s) { b.on_sample(t, s); });
    for (auto& o : take(b, static_cast<int64_t>(k) * kMs)) got.push_back(o);
  }
  for (auto& o : take(b, 1000 * kMs, true)) got.push_back(o);
  std::map<uint32_t, std::vector<msg::Observation>> per;
  for (const auto& o : got) per[o.actuator_id].push_back(o);
  ASSERT_EQ(per.size(), 2u);
  for (const auto& [a, obs] : per) {
    // One at t = 0 ms, then every 25 ms: 40 in 1 s, and the final flush.
    EXPECT_GE(obs.size(), 40u) << a;
    EXPECT_LE(obs.size(), 42u) << a;
    std::vector<msg::ObservedPoint> pts;
    for (std::size_t i = 0; i < obs.size(); ++i) {
      EXPECT_EQ(obs[i].seq, i) << a;
      EXPECT_DOUBLE_EQ(obs[i].decimation_s, 0.005);
      ASSERT_LE(obs[i].n_points, hasel_OBSERVATION_POINTS);
      EXPECT_LE(obs[i].n_points, 6u) << "at real-time pace a batch holds ~5 points";
      for (uint32_t k = 0; k < obs[i].n_points; ++k) pts.push_back(obs[i].points[k]);
      for (uint32_t k = obs[i].n_points; k < hasel_OBSERVATION_POINTS; ++k)
        EXPECT_EQ(obs[i].points[k].sample_time_ns, 0) << "unused slots are zero";
    }
    ASSERT_EQ(pts.size(), 200u) << a;
    for (std::size_t i = 0; i < pts.size(); ++i) {
      const Tick t = make_tick(a, 5 * i);
      EXPECT_EQ(pts[i].sample_time_ns, t.m.sample_time_ns);
      EXPECT_EQ(pts[i].q_m, t.m.q_m);
      EXPECT_EQ(pts[i].q_ref_m, t.r.q_ref_m);
      EXPECT_EQ(pts[i].v_monitor_V, t.m.v_monitor_V);
      EXPECT_EQ(pts[i].i_A, t.m.i_A);
      // The command of the same sample time (computed from this measurement).
      EXPECT_EQ(pts[i].v_cmd_V, t.c.v_cmd_V);
    }
    // The last one carries the last samples exactly as they came.
    const msg::Observation& last = obs.back();
    const Tick t = make_tick(a, 999);
    EXPECT_EQ(last.present, hasel_OBS_REFERENCE | hasel_OBS_MEASUREMENT |
                                hasel_OBS_VOLTAGE_COMMAND | hasel_OBS_CONTROLLER_STATUS |
                                hasel_OBS_AMPLIFIER_STATUS);
    EXPECT_TRUE(same_bytes(last.reference, t.r));
    EXPECT_TRUE(same_bytes(last.measurement, t.m));
    EXPECT_TRUE(same_bytes(last.voltage_command, t.c));
    EXPECT_TRUE(same_bytes(last.controller_status, t.s));
    EXPECT_TRUE(same_bytes(last.amplifier_status, make_tick(a, 990).amp));
    EXPECT_EQ(last.sample_time_ns, t.m.sample_time_ns);
    EXPECT_EQ(last.actuator_id, a);
  }
  EXPECT_EQ(b.points_dropped(), 0u);
}

// A lockstep rig faster than real time: a full batch goes out at once, whatever the rate;
// nothing new, nothing goes out.
TEST(ObservationBuilder, FullBatchesGoOutAtOnceAndNothingNewSendsNothing) {
  observe::ObservationConfig cfg;
  cfg.decimation_s = 0;  // every measurement is a point
  cfg.rate_hz = 1;
  ObservationBuilder b(cfg);
  EXPECT_TRUE(take(b, 0).empty());
  for (uint64_t k = 0; k < 200; ++k)
    feed(make_tick(0, k), k, [&](std::size_t t, const void* s) { b.on_sample(t, s); });
  auto first = take(b, 0);  // never sent: due at once, the 200 points in 64 + 64 + 64 + 8
  ASSERT_EQ(first.size(), 4u);
  EXPECT_EQ(first[0].n_points, 64u);
  EXPECT_EQ(first[3].n_points, 8u);
  EXPECT_EQ(first[3].points[7].sample_time_ns, 199 * kMs);
  EXPECT_TRUE(take(b, 10 * kMs).empty()) << "nothing new";
  for (uint64_t k = 200; k < 300; ++k)
    feed(make_tick(0, k), k, [&](std::size_t t, const void* s) { b.on_sample(t, s); });
  auto full = take(b, 20 * kMs);  // 100 points, 0.98 s before the next is due
  ASSERT_EQ(full.size(), 1u);
  EXPECT_EQ(full[0].n_points, 64u);
  EXPECT_EQ(full[0].points[0].sample_time_ns, 200 * kMs);
  EXPECT_EQ(full[0].seq, 4u);
  EXPECT_TRUE(take(b, 500 * kMs).empty()) << "36 points wait for the rate";
  auto rest = take(b, 1020 * kMs);
  ASSERT_EQ(rest.size(), 1u);
  EXPECT_EQ(rest[0].n_points, 36u);
  EXPECT_EQ(rest[0].points[35].sample_time_ns, 299 * kMs);
}

TEST(ObservationBuilder, IgnoresOtherTopicsDropsBeyondMaxPendingAndRejectsBadConfig) {
  observe::ObservationConfig cfg;
  cfg.decimation_s = 0;
  cfg.max_pending = 100;
  ObservationBuilder b(cfg);
  msg::SimTruth truth{};
  msg::Heartbeat hb{};
  EXPECT_FALSE(b.on_sample(kTruth, &truth));
  EXPECT_FALSE(b.on_sample(kHb, &hb));
  EXPECT_TRUE(take(b, 0).empty());
  for (uint64_t k = 0; k < 150; ++k) {
    const Tick t = make_tick(0, k);
    EXPECT_TRUE(b.on_sample(kMeas, &t.m));
  }
  EXPECT_EQ(b.points_dropped(), 0u) << "the points wait for their commands";
  const auto out = take(b, 0, true);
  EXPECT_EQ(b.points_dropped(), 50u);
  ASSERT_EQ(out.size(), 2u);
  EXPECT_EQ(out[0].points[0].sample_time_ns, 50 * kMs) << "the oldest were dropped";
  EXPECT_EQ(out[0].present, static_cast<uint32_t>(hasel_OBS_MEASUREMENT));
  for (auto bad : {-1.0, std::numeric_limits<double>::infinity()}) {
    observe::ObservationConfig c;
    c.decimation_s = bad;
    EXPECT_THROW(ObservationBuilder{c}, std::invalid_argument);
  }
  for (auto bad : {0.0, -5.0, 2000.0}) {
    observe::ObservationConfig c;
    c.rate_hz = bad;
    EXPECT_THROW(ObservationBuilder{c}, std::invalid_argument);
  }
  observe::ObservationConfig c;
  c.max_pending = 10;
  EXPECT_THROW(ObservationBuilder{c}, std::invalid_argument);
}

// A reader that was not scheduled for a while takes a burst: the tap hands each topic's samples
// in turn, so all its Measurements come before all its VoltageCommands, and the command of the
// burst's last Measurement only comes with the next drain (the controller was still computing
// it), or its Reference does (another writer's datagram, late). Every point still carries the
// command and the reference of its own sample time, not the last command of the previous drain; a
// Measurement whose command never comes goes out after the next drain with the latest earlier
// command.
TEST(ObservationBuilder, PointsOfABurstCarryTheCommandAndReferenceOfTheirOwnSampleTime) {
  observe::ObservationConfig cfg;
  cfg.decimation_s = 0.001;  // every Measurement is a point
  ObservationBuilder b(cfg);
  LiveState raw(observe::LiveConfig{0.001, 6000, 3.0}),
      viaobs(observe::LiveConfig{0.001, 6000, 3.0});
  std::vector<msg::ObservedPoint> pts;
  int64_t newest_cmd_seq = -1;  // the last VoltageCommand delivered
  // The dashboard's latest VoltageCommand after a drain: the newest of the burst, both from
  // the rig topics and from the Observations, not one of an earlier drain.
  const auto shown_cmd_seq = [](const LiveState& s) {
    LiveState::Cursor c;
    const auto u = s.update(c, 0);
    return u["actuators"]["0"]["latest"]["hasel/eng/voltage_command"]["seq"].get<int64_t>();
  };
  // One drain: ticks [from, to) in reader order; the last tick's command (or, with ref_late,
  // its reference) only comes in the next drain.
  const auto drain = [&](uint64_t from, uint64_t to, bool ref_late, bool prev_ref_late,
                         int64_t now_ns) {
    std::vector<Tick> ticks;
    for (uint64_t k = from; k < to; ++k) ticks.push_back(make_tick(0, k));
    const auto both = [&](std::size_t t, const void* s) {
      b.on_sample(t, s);
      raw.on_sample(t, s, 1, 0);
      if (t == kCmd)
        newest_cmd_seq = static_cast<int64_t>(static_cast<const msg::VoltageCommand*>(s)->seq);
    };
    const Tick prev = make_tick(0, from - 1);
    if (from > 0 && prev_ref_late) both(kRef, &prev.r);
    for (std::size_t i = 0; i < ticks.size(); ++i) {
      if (!(ref_late && i + 1 == ticks.size())) both(kRef, &ticks[i].r);
    }
    for (const Tick& t : ticks) both(kMeas, &t.m);
    if (from > 0 && !prev_ref_late) both(kCmd, &prev.c);
    for (std::size_t i = 0; i < ticks.size(); ++i) {
      if (ref_late || i + 1 < ticks.size()) both(kCmd, &ticks[i].c);
    }
    raw.end_drain(now_ns);
    for (const auto& o : take(b, now_ns)) {
      viaobs.on_sample(observe::kObservationTopic, &o, 9, 0);
      for (uint32_t k = 0; k < o.n_points; ++k) pts.push_back(o.points[k]);
    }
    if (newest_cmd_seq >= 0) {
      EXPECT_EQ(shown_cmd_seq(raw), newest_cmd_seq) << "drain up to " << to;
      EXPECT_EQ(shown_cmd_seq(viaobs), newest_cmd_seq) << "drain up to " << to;
    }
  };
  for (uint64_t d = 0; d < 5; ++d) {
    drain(100 * d, 100 * d + 100, d % 2 == 1, d % 2 == 0, static_cast<int64_t>(d) * 50 * kMs);
    EXPECT_EQ(pts.size(), 100 * d + 99) << "the last point waits for its command or reference";
  }
  drain(500, 500, false, false, 300 * kMs);  // the last late command, no new measurement
  ASSERT_EQ(pts.size(), 500u);
  for (std::size_t i = 0; i < pts.size(); ++i) {
    const Tick t = make_tick(0, i);
    EXPECT_EQ(pts[i].sample_time_ns, t.m.sample_time_ns);
    EXPECT_EQ(pts[i].v_cmd_V, t.c.v_cmd_V) << "point " << i;
    EXPECT_EQ(pts[i].q_ref_m, t.r.q_ref_m) << "point " << i;
  }
  const auto tr = raw.trace(0);
  ASSERT_EQ(tr.size(), pts.size());
  const auto to = viaobs.trace(0);
  ASSERT_EQ(to.size(), pts.size());
  for (std::size_t i = 0; i < tr.size(); ++i) {
    EXPECT_EQ(tr[i].t_ns, pts[i].sample_time_ns);
    EXPECT_EQ(tr[i].v_cmd_V, pts[i].v_cmd_V);
    EXPECT_EQ(to[i].t_ns, pts[i].sample_time_ns);
    EXPECT_EQ(to[i].v_cmd_V, pts[i].v_cmd_V);
  }

  // A command that never comes: the point waits 0.1 s of wall time, then takes the latest
  // earlier command.
  const Tick m = make_tick(0, 600);
  b.on_sample(kMeas, &m.m);
  for (const auto& o : take(b, 400 * kMs)) EXPECT_EQ(o.n_points, 0u) << "waits for its command";
  for (const auto& o : take(b, 499 * kMs)) EXPECT_EQ(o.n_points, 0u) << "waits 0.1 s";
  const auto late = take(b, 500 * kMs);
  ASSERT_EQ(late.size(), 1u);
  ASSERT_EQ(late[0].n_points, 1u);
  EXPECT_EQ(late[0].points[0].sample_time_ns, m.m.sample_time_ns);
  EXPECT_EQ(late[0].points[0].v_cmd_V, make_tick(0, 499).c.v_cmd_V);
  EXPECT_EQ(b.points_dropped(), 0u);
}

// The dashboard's state is the same whether it reads the rig topics or the Observations made
// of them: trace points, latest samples (as JSON) and counters.
TEST(ObservationBuilder, LiveStateFromObservationsEqualsLiveStateFromTheRigTopics) {
  LiveState raw, viaobs;
  ObservationBuilder b;
  for (uint64_t k = 0; k < 2000; ++k) {
    for (uint32_t a : {0u, 1u}) {
      feed(make_tick(a, k), k, [&](std::size_t t, const void* s) {
        raw.on_sample(t, s, 7, 0);
        b.on_sample(t, s);
      });
    }
    if (k % 3 == 0) {  // a publisher that drains every 3 ms
      b.take_due(static_cast<int64_t>(k) * kMs, [&](const msg::Observation& o) {
        viaobs.on_sample(observe::kObservationTopic, &o, 9, 0);
      });
    }
  }
  b.take_due(
      2000 * kMs,
      [&](const msg::Observation& o) { viaobs.on_sample(observe::kObservationTopic, &o, 9, 0); },
      true);
  for (uint32_t a : {0u, 1u}) {
    const auto tr = raw.trace(a), to = viaobs.trace(a);
    ASSERT_EQ(tr.size(), 400u);
    ASSERT_EQ(to.size(), tr.size());
    for (std::size_t i = 0; i < tr.size(); ++i) {
      EXPECT_EQ(to[i].t_ns, tr[i].t_ns);
      EXPECT_EQ(to[i].q_ref_m, tr[i].q_ref_m);
      EXPECT_EQ(to[i].q_m, tr[i].q_m);
      EXPECT_EQ(to[i].v_cmd_V, tr[i].v_cmd_V);
      EXPECT_EQ(to[i].v_monitor_V, tr[i].v_monitor_V);
      EXPECT_EQ(to[i].i_A, tr[i].i_A);
      EXPECT_EQ(to[i].e_m, tr[i].e_m);
    }
  }
  LiveState::Cursor c1, c2;
  auto u1 = raw.update(c1, 0), u2 = viaobs.update(c2, 0);
  EXPECT_EQ(u1["actuators"], u2["actuators"]);
  EXPECT_EQ(u1["counters"]["deadline_misses"], u2["counters"]["deadline_misses"]);
  EXPECT_EQ(u2["counters"]["deadline_misses"], 2 * 19);
  EXPECT_EQ(u2["counters"]["observer_lost"], 0);
  EXPECT_GT(u2["counters"]["observer_received"].get<uint64_t>(), 100u);
}

TEST(ObservationBuilder, LiveStateCountsMissingObservationsAsLost) {
  LiveState s;
  msg::Observation o{};
  o.actuator_id = 2;
  for (uint64_t seq : {0u, 1u, 5u, 6u}) {
    o.seq = seq;
    s.on_sample(observe::kObservationTopic, &o, 1, 0);
  }
  LiveState::Cursor c;
  const auto u = s.update(c, 0);
  EXPECT_EQ(u["counters"]["observer_lost"], 3);
  EXPECT_EQ(u["counters"]["observer_received"], 4);
  EXPECT_TRUE(u["actuators"]["2"]["latest"].empty()) << "no sample present, none shown";
}
