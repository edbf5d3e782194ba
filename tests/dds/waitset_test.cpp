// WaitSet wake-ups: data, guard condition, timeout.
#include <gtest/gtest.h>

#include <algorithm>
#include <mutex>
#include <thread>

#include "samples.hpp"
#include "test_support.hpp"

namespace hasel::dds::test {
namespace {

TEST(WaitSet, WakesOnData) {
  auto pub = participant(kWaitSetData);
  auto sub = participant(kWaitSetData);
  Topic<msg::VoltageCommand> pt(pub), st(sub);
  DataWriter<msg::VoltageCommand> w(pub, pt);
  DataReader<msg::VoltageCommand> r(sub, st);
  ASSERT_TRUE(w.wait_for_readers(1, 5s));

  WaitSet ws(sub);
  ReadCondition data(r);
  GuardCondition shutdown(sub);
  ws.attach(data);
  ws.attach(shutdown);

  std::thread writer([&] {
    std::this_thread::sleep_for(50ms);
    w.write(make_sample<msg::VoltageCommand>(1));
  });
  const auto t0 = std::chrono::steady_clock::now();
  WaitResult fired = ws.wait(5s);
  const auto waited = std::chrono::steady_clock::now() - t0;
  writer.join();
  ASSERT_EQ(fired.size(), 1u);
  EXPECT_TRUE(fired.contains(data));
  EXPECT_FALSE(fired.contains(shutdown));
  EXPECT_LT(waited, 4s);
  EXPECT_EQ(r.take().size(), 1u);

  // Taken: the read condition is no longer triggered.
  EXPECT_TRUE(ws.wait(20ms).empty());
}

TEST(WaitSet, WakesOnGuardConditionFromAnotherThread) {
  auto p = participant(kWaitSetGuard);
  Topic<msg::Reference> t(p);
  DataReader<msg::Reference> r(p, t);
  WaitSet ws(p);
  ReadCondition data(r);
  GuardCondition shutdown(p);
  ws.attach(data);
  ws.attach(shutdown);
  EXPECT_FALSE(shutdown.triggered());

  std::thread stopper([&] {
    std::this_thread::sleep_for(50ms);
    shutdown.trigger();
  });
  WaitResult fired = ws.wait(5s);
  stopper.join();
  ASSERT_EQ(fired.size(), 1u);
  EXPECT_TRUE(fired.contains(shutdown));
  EXPECT_TRUE(shutdown.triggered());

  // A guard stays triggered until reset (so no service misses a shutdown request).
  EXPECT_TRUE(ws.wait(10ms).contains(shutdown));
  shutdown.reset_trigger();
  EXPECT_TRUE(ws.wait(10ms).empty());

  ws.detach(shutdown);
  shutdown.trigger();
  EXPECT_TRUE(ws.wait(10ms).empty()) << "a detached condition must not wake the waitset";
}

TEST(WaitSet, TimeoutReturnsNothing) {
  auto p = participant(kWaitSetTimeout);
  Topic<msg::Reference> t(p);
  DataReader<msg::Reference> r(p, t);
  WaitSet ws(p);
  ReadCondition data(r);
  GuardCondition guard(p);
  ws.attach(data);
  ws.attach(guard);
  const auto t0 = std::chrono::steady_clock::now();
  WaitResult fired = ws.wait(100ms);
  const auto waited = std::chrono::steady_clock::now() - t0;
  EXPECT_TRUE(fired.empty());
  EXPECT_GE(waited, 90ms);
  EXPECT_LT(waited, 2s);

  WaitSet empty_ws(p);  // nothing attached: still just times out
  EXPECT_TRUE(empty_ws.wait(10ms).empty());
}

}  // namespace
}  // namespace hasel::dds::test

namespace hasel::dds::test {
namespace {

// The data-available listener runs the callback for every sample (here, with writer and reader
// in one process, Cyclone delivers in the writing thread itself), can take and write there,
// and after remove_listener() nothing runs and the samples stay in the cache.
TEST(DataReaderListener, TakesEverySampleOnTheDeliveryThreadUntilRemoved) {
  auto pub = participant(kListenerData);
  auto sub = participant(kListenerData);
  Topic<msg::VoltageCommand> pt(pub), st(sub);
  Topic<msg::DacCommand> echo_pub_t(sub), echo_sub_t(pub);
  DataWriter<msg::VoltageCommand> w(pub, pt, qos_for(Profile::kLockstep));
  DataReader<msg::VoltageCommand> r(sub, st, qos_for(Profile::kLockstep));
  DataWriter<msg::DacCommand> echo_w(sub, echo_pub_t, qos_for(Profile::kLockstep));
  DataReader<msg::DacCommand> echo_r(pub, echo_sub_t, qos_for(Profile::kLockstep));
  ASSERT_TRUE(w.wait_for_readers(1, 5s));
  ASSERT_TRUE(echo_w.wait_for_readers(1, 5s));

  std::mutex mu;
  std::vector<uint64_t> seqs;
  r.on_data_available([&] {
    for (const auto& c : r.take()) {  // take and write inside the listener
      msg::DacCommand d{};
      d.seq = c.seq;
      echo_w.write(d);
      std::lock_guard<std::mutex> lk(mu);
      seqs.push_back(c.seq);
    }
  });
  constexpr uint64_t kN = 50;
  for (uint64_t k = 0; k < kN; ++k) w.write(make_sample<msg::VoltageCommand>(k));
  const auto echoes = take_n(pub, echo_r, kN);
  ASSERT_EQ(echoes.size(), kN);
  std::vector<uint64_t> echoed;
  for (const auto& e : echoes) echoed.push_back(e.seq);
  std::sort(echoed.begin(), echoed.end());  // one instance per sample: take order is per instance
  for (uint64_t k = 0; k < kN; ++k) EXPECT_EQ(echoed[k], make_sample<msg::VoltageCommand>(k).seq);
  {
    std::lock_guard<std::mutex> lk(mu);
    ASSERT_EQ(seqs.size(), kN);
  }

  r.remove_listener();
  w.write(make_sample<msg::VoltageCommand>(kN));
  const auto left = take_n(sub, r, 1);  // stays in the cache for the WaitSet
  ASSERT_EQ(left.size(), 1u);
  EXPECT_EQ(left[0].seq, make_sample<msg::VoltageCommand>(kN).seq);
  std::lock_guard<std::mutex> lk(mu);
  EXPECT_EQ(seqs.size(), kN);
}

}  // namespace
}  // namespace hasel::dds::test
