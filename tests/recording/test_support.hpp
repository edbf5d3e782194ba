// Helpers of the recording tests. Domain ids 200-219 belong to this suite (see README of
// services/recorder): 200 recorder end to end, 201 recorder late join (transient-local), 202
// recorder killed and restarted (segments).
#pragma once

#include <gtest/gtest.h>
#include <unistd.h>

#include <cstring>
#include <filesystem>
#include <string>

#include "hasel/dds/topics.hpp"

namespace hasel::recording::test {

enum DomainIds : uint32_t {
  kRecorderEndToEnd = 200,
  kRecorderLateJoin = 201,
  kRecorderRestart = 202,
  kLastReserved = 219
};

// A fresh directory per test and process.
inline std::filesystem::path temp_dir() {
  const auto* info = ::testing::UnitTest::GetInstance()->current_test_info();
  auto dir =
      std::filesystem::temp_directory_path() / ("hasel-rec-" + std::to_string(::getpid()) + "-" +
                                                info->test_suite_name() + "-" + info->name());
  std::filesystem::remove_all(dir);
  std::filesystem::create_directories(dir);
  return dir;
}

template <typename T>
T zeroed() {
  T s;
  std::memset(&s, 0, sizeof s);
  return s;
}

inline msg::Measurement measurement(uint32_t act, uint64_t seq, int64_t t_ns, double q) {
  auto m = zeroed<msg::Measurement>();
  m.actuator_id = act;
  m.seq = seq;
  m.sample_time_ns = m.source_time_ns = t_ns;
  m.q_m = q;
  m.i_A = q * 1e-3;
  m.v_monitor_V = 100 + q;
  m.q_est_m = q * 0.9;
  return m;
}

inline msg::SimTruth truth(uint32_t act, uint64_t seq, int64_t t_ns, double v) {
  auto s = zeroed<msg::SimTruth>();
  s.actuator_id = act;
  s.seq = seq;
  s.sample_time_ns = s.source_time_ns = t_ns;
  s.q_m = v * 1e-6;
  s.v_applied_V = v;
  s.i_A = 1e-6;
  s.load_mass_kg = 0.06;
  return s;
}

}  // namespace hasel::recording::test
