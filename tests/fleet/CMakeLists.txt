# Many actuators per deployment (issue 5 section 5). fleet_unit_tests: the actuator sets of a
# config and the routing helpers (no DDS). fleet_integration_tests: 4 actuators served by one
# process per service, lockstep and real time, with the recorder (domain ids 230-239, loopback,
# run serially). The run harness is tools/bench_fleet/fleet_run.hpp (shared with bench_fleet).
hasel_add_gtest(fleet_unit_tests
  SOURCES test_actuators.cpp
  LIBS hasel_service
  LABELS services)
hasel_add_gtest(fleet_integration_tests SERIAL
  SOURCES test_fleet.cpp
  LIBS hasel_service hasel_control_sim hasel_recording hasel_deploy
  LABELS integration)
target_include_directories(fleet_integration_tests PRIVATE ${HASEL_SOURCE_DIR}/tools/bench_fleet)
hasel_fleet_executables(fleet_integration_tests)
