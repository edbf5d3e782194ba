#include <gtest/gtest.h>

#include <cmath>

#include "hasel/control/reference.hpp"

using namespace hasel::control;

TEST(Reference, RampsAndHoldsChainFromTheirStart) {
  Trajectory tr(0.0);
  tr.ramp(1e-3, 0.5).hold(1.0).ramp(3e-3, 1.0).step(2e-3, 0.5);
  EXPECT_DOUBLE_EQ(tr.duration_s(), 3.0);
  EXPECT_NEAR(tr(0.25).q_m, 0.5e-3, 1e-15);
  EXPECT_NEAR(tr(0.25).dq_mps, 2e-3, 1e-15);
  EXPECT_NEAR(tr(1.0).q_m, 1e-3, 1e-15);
  EXPECT_EQ(tr(1.0).dq_mps, 0.0);
  EXPECT_NEAR(tr(2.0).q_m, 2e-3, 1e-15);
  EXPECT_NEAR(tr(2.6).q_m, 2e-3, 1e-15);   // the step
  EXPECT_NEAR(tr(10.0).q_m, 2e-3, 1e-15);  // held after the end
  EXPECT_EQ(tr(10.0).segment, -1);
}

TEST(Reference, DerivativesMatchFiniteDifferences) {
  Trajectory tr(1e-3);
  tr.sine(1e-3, 0.5e-3, 3.0, 1.0, 0.3)
      .multisine(1e-3, {{0.2e-3, 1.0, 0.0}, {0.1e-3, 7.0, 1.0}}, 1.0)
      .chirp(1e-3, 0.3e-3, 1.0, 9.0, 2.0);
  const double h = 1e-6;
  for (double t : {0.1, 0.77, 1.3, 1.9, 2.2, 2.9, 3.6}) {
    const auto a = tr(t - h), b = tr(t + h), c = tr(t);
    EXPECT_NEAR(c.dq_mps, (b.q_m - a.q_m) / (2 * h), 1e-6 * std::max(1.0, std::fabs(c.dq_mps)))
        << t;
    EXPECT_NEAR(c.ddq_mps2, (b.dq_mps - a.dq_mps) / (2 * h),
                1e-4 * std::max(1.0, std::fabs(c.ddq_mps2)))
        << t;
  }
}

TEST(Reference, ParseErrorsNameTheKey) {
  const nlohmann::json bad = nlohmann::json::parse(
      R"([{"type":"ramp","to_m":0.001,"duration_s":1},{"type":"sine","offset_m":0.001,
          "amplitude_m":0.0005,"duration_s":1}])");
  try {
    parse_trajectory(bad, 0.0, "x.json");
    FAIL() << "accepted a sine without frequency";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("x.json: reference[1].frequency_Hz"), std::string::npos)
        << e.what();
  }
  EXPECT_THROW(parse_trajectory(nlohmann::json::parse(R"([{"type":"wobble"}])"), 0, "y"),
               std::invalid_argument);
}
