# Unit tests of common/dds. Loopback only; domain ids 100-149 (map in test_support.hpp and
# README.md of common/dds).
hasel_add_gtest(hasel_dds_tests
  SOURCES
    lifetime_test.cpp
    qos_test.cpp
    roundtrip_test.cpp
    waitset_test.cpp
    security_monitor_test.cpp
  LIBS hasel_dds
  LABELS dds
)
