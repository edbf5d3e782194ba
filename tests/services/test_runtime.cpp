#include <cmath>
#include <algorithm>
#include <vector>
#include <gtest/gtest.h>

#include <cstdio>
#include <fstream>

#include "hasel/service/runtime.hpp"

using namespace hasel::service;

namespace {
std::string write_tmp(const std::string& name, const std::string& text) {
  const std::string p = ::testing::TempDir() + "/" + name;
  std::ofstream(p) << text;
  return p;
}
}  // namespace

TEST(ServiceConfig, ErrorsNameFileAndKey) {
  const auto p = write_tmp("svc_bad.json", R"({"period_s": "fast", "amplifier_output": {"watchdog_periods": 0}})");
  Options o;
  o.config_path = p;
  try {
    load_common(o, "amplifier_output");
    FAIL() << "no error";
  } catch (const ConfigError& e) {
    EXPECT_EQ(e.file(), p);
    EXPECT_EQ(e.key(), "period_s");
    EXPECT_NE(std::string(e.what()).find("expected a number"), std::string::npos);
  }
  const Config c = Config::load(p);
  try {
    c.section("amplifier_output").integer("watchdog_periods", 3, 1, 100);
    FAIL();
  } catch (const ConfigError& e) {
    EXPECT_EQ(e.key(), "amplifier_output.watchdog_periods");
  }
  EXPECT_THROW(c.section("amplifier_output").allow_only({"gain_V_per_V"}), ConfigError);
}

TEST(ServiceConfig, MissingFileAndBadJson) {
  Options o;
  o.config_path = "/nonexistent/x.json";
  EXPECT_THROW(load_common(o, "controller"), ConfigError);
  o.config_path = write_tmp("svc_broken.json", "{ nope");
  EXPECT_THROW(load_common(o, "controller"), ConfigError);
}

TEST(ServiceConfig, CommandLineOverridesFile) {
  Options o;
  o.config_path = write_tmp("svc_ok.json", R"({"domain_id": 3, "mode": "realtime", "actuator_id": 2})");
  o.domain = 7;
  o.mode = Mode::kLockstep;
  const Common c = load_common(o, "controller");
  EXPECT_EQ(c.domain, 7);
  EXPECT_EQ(c.mode, Mode::kLockstep);
  EXPECT_EQ(c.instance, "controller-2");
  EXPECT_EQ(c.period_ns, 1000000);
}

TEST(LatencyStats, PercentilesAndMisses) {
  LatencyStats s;
  for (int i = 1; i <= 1000; ++i) s.add(i * 1000, 990000);
  EXPECT_EQ(s.count(), 1000u);
  EXPECT_EQ(s.deadline_misses(), 10u);
  EXPECT_NEAR(s.p50(), 500000, 2000);
  EXPECT_NEAR(s.p99(), 990000, 2000);
  EXPECT_EQ(s.max(), 1000000);
}

TEST(LatencyStats, HistogramPercentilesMatchOrderStatistics) {
  // Log-normal-ish latencies over six decades: every percentile within 0.2 % of the exact
  // order statistic, and the run length does not matter (no window).
  LatencyStats s;
  std::vector<int64_t> v;
  uint64_t x = 12345;
  for (int i = 0; i < 200000; ++i) {
    x = x * 6364136223846793005ULL + 1442695040888963407ULL;
    const double u = static_cast<double>(x >> 11) / 9007199254740992.0;
    const auto lat = static_cast<int64_t>(std::pow(10.0, 1.0 + 6.0 * u));
    v.push_back(lat);
    s.add(lat);
  }
  std::sort(v.begin(), v.end());
  for (double p : {0.0, 0.01, 0.5, 0.9, 0.99, 0.999, 1.0}) {
    const auto exact = v[static_cast<size_t>(p * static_cast<double>(v.size() - 1))];
    EXPECT_NEAR(static_cast<double>(s.percentile(p)), static_cast<double>(exact),
                std::max(1.0, 0.002 * static_cast<double>(exact))) << "p = " << p;
  }
  EXPECT_EQ(s.max(), v.back());
  s.add(-5);  // clock skew: counted as 0, not a crash
  EXPECT_EQ(s.percentile(0.0), 0);
}

TEST(PeriodicSchedule, CountsLateTicks) {
  PeriodicSchedule p(1000);
  LatencyStats s;
  p.start(0);
  p.tick(10, &s);     // on time
  p.tick(3500, &s);   // 2.5 periods late
  EXPECT_EQ(s.deadline_misses(), 1u);
  EXPECT_EQ(p.next_deadline(), 2000);  // one period per tick (no catch-up burst below 20 periods)
}
