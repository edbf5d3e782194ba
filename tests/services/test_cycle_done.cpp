// CycleDoneTally (common/service/cycle_done.hpp): one CycleDone k per process, once every
// actuator it serves is done with tick k, whatever order the ticks complete in.
#include <gtest/gtest.h>

#include "hasel/dds/strings.hpp"
#include "hasel/service/cycle_done.hpp"

using hasel::service::CycleDoneTally;

TEST(CycleDoneTally, OneActuatorAnswersEveryTickWithItsId) {
  CycleDoneTally t("controller-7", 7, 1);
  const auto d0 = t.done(0, 0);
  ASSERT_TRUE(d0.has_value());
  EXPECT_EQ(d0->tick, 0u);
  EXPECT_EQ(d0->seq, 0u);
  EXPECT_EQ(d0->actuator_id, 7u);
  EXPECT_EQ(std::string(hasel::dds::get_string(d0->service)), "controller-7");
  const auto d1 = t.done(1, 1000000);
  ASSERT_TRUE(d1.has_value());
  EXPECT_EQ(d1->seq, 1u);
  EXPECT_EQ(d1->sample_time_ns, 1000000);
  EXPECT_EQ(d1->source_time_ns, 1000000);
}

TEST(CycleDoneTally, ManyActuatorsAnswerOnceWhenTheLastIsDone) {
  CycleDoneTally t("sensor_acquisition-0..2", 0, 3);
  EXPECT_FALSE(t.done(5, 5000).has_value());
  EXPECT_FALSE(t.done(6, 6000).has_value());  // tick 6 starts before tick 5 is complete
  EXPECT_FALSE(t.done(5, 5000).has_value());
  EXPECT_EQ(t.open_ticks(), 2u);
  const auto d5 = t.done(5, 5000);
  ASSERT_TRUE(d5.has_value());
  EXPECT_EQ(d5->tick, 5u);
  EXPECT_EQ(d5->actuator_id, hasel_ALL_ACTUATORS);
  EXPECT_EQ(t.open_ticks(), 1u);
  EXPECT_FALSE(t.done(6, 6000).has_value());
  const auto d6 = t.done(6, 6000);
  ASSERT_TRUE(d6.has_value());
  EXPECT_EQ(d6->seq, d5->seq + 1);
  EXPECT_EQ(t.open_ticks(), 0u);
}

TEST(CycleDoneTally, AllDoneCountsOnTheSameSequence) {
  CycleDoneTally t("reference_generator-0..3", 0, 4);
  EXPECT_EQ(t.all_done(0, 0).seq, 0u);
  const auto d = t.all_done(1, 1000);
  EXPECT_EQ(d.seq, 1u);
  EXPECT_EQ(d.tick, 1u);
  EXPECT_EQ(d.actuator_id, hasel_ALL_ACTUATORS);
}
