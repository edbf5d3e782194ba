#include "hasel/sim/input_signal.hpp"

#include <gtest/gtest.h>

#include <cmath>

namespace hasel::sim {
namespace {

TEST(InputSignal, InterpolatesAndJumps) {
  const auto s = step_input(5000, 0.1, 1.0);
  EXPECT_EQ(s(0.05), 0.0);
  EXPECT_EQ(s(0.1), 5000.0);  // right-hand value at the jump
  EXPECT_EQ(s(0.5), 5000.0);
  EXPECT_TRUE(s.jumps_at(0.1));
  EXPECT_FALSE(s.jumps_at(0.5));
  const auto r = ramp_input(0, 1000, 0.0, 1.0, 2.0);
  EXPECT_NEAR(r(0.25), 250.0, 1e-12);
  EXPECT_EQ(r(1.5), 1000.0);
  EXPECT_EQ(s.next_knot_after(0.05), 0.1);
}

TEST(InputSignal, AppendShiftedConcatenates) {
  auto s = constant_input(1000, 1.0);
  s.append_shifted(ramp_input(0, 2000, 0.0, 1.0, 1.0));
  EXPECT_EQ(s.end_time(), 2.0);
  EXPECT_NEAR(s(1.5), 1000.0, 1e-9);
  EXPECT_TRUE(s.jumps_at(1.0));
}

TEST(InputSignal, RejectsBadKnots) {
  EXPECT_THROW(PiecewiseLinear({0, 1}, {0}), std::invalid_argument);
  EXPECT_THROW(PiecewiseLinear({0, 2, 1}, {0, 0, 0}), std::invalid_argument);
  EXPECT_THROW(PiecewiseLinear({0, NAN}, {0, 0}), std::invalid_argument);
  EXPECT_THROW(sine_input(0, 1, 0.0, 1.0), std::invalid_argument);
}

TEST(InputSignal, SineHasItsFrequency) {
  const auto s = sine_input(100, 50, 2.0, 1.0);
  EXPECT_NEAR(s(0.125), 150.0, 0.1);  // quarter period of 2 Hz
  EXPECT_NEAR(s(0.375), 50.0, 0.1);
}

}  // namespace
}  // namespace hasel::sim
