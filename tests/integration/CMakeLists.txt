# Multi-process tests: the five services over Cyclone DDS on loopback (label integration).
# Domain ids 150-169 belong to test_rig.cpp, 170-179 to test_device.cpp (device partitions,
# IIO backend, shadow twin), 181-186 and 84-85 to test_safe_state.cpp (kill / stop of each
# service; restart of the reference generator and of the controller),
# 80-82 (and the intruder's local id 221, mapped onto them) to test_security.cpp (DDS Security, rogue participants),
# 90-94 to test_container.cpp (the services composed in one `hasel container` process).
hasel_add_gtest(integration_tests SERIAL
  SOURCES test_rig.cpp
  LIBS hasel_service hasel_control_sim hasel_deploy
  LABELS integration)
hasel_add_gtest(device_integration_tests SERIAL
  SOURCES test_device.cpp
  LIBS hasel_service hasel_control_sim hasel_recording hasel_io hasel_deploy
  LABELS integration)
hasel_add_gtest(safe_state_tests SERIAL
  SOURCES test_safe_state.cpp
  LIBS hasel_service hasel_deploy
  LABELS integration)
hasel_add_gtest(security_tests SERIAL
  SOURCES test_security.cpp
  LIBS hasel_service hasel_deploy
  LABELS integration)
target_compile_definitions(security_tests PRIVATE HASEL_CLI_EXE="$<TARGET_FILE:hasel>")
add_dependencies(security_tests hasel)
hasel_add_gtest(container_tests SERIAL
  SOURCES test_container.cpp
  LIBS hasel_service hasel_deploy
  LABELS integration)
target_compile_definitions(container_tests PRIVATE HASEL_CLI_EXE="$<TARGET_FILE:hasel>")
add_dependencies(container_tests hasel)
foreach(svc reference_generator sensor_acquisition controller amplifier_output plant_simulator)
  string(TOUPPER ${svc} SVC)
  foreach(t integration_tests device_integration_tests safe_state_tests security_tests
      container_tests)
    target_compile_definitions(${t} PRIVATE HASEL_${SVC}_EXE="$<TARGET_FILE:${svc}>")
    add_dependencies(${t} ${svc})
  endforeach()
endforeach()
foreach(t device_integration_tests safe_state_tests security_tests container_tests)
  target_compile_definitions(${t} PRIVATE HASEL_RECORDER_EXE="$<TARGET_FILE:recorder>")
  add_dependencies(${t} recorder)
endforeach()
# The run health verdict of `hasel rig` / `hasel launch` (domain ids 187-189, 75).
hasel_add_gtest(health_integration_tests SERIAL
  SOURCES test_health.cpp
  LIBS nlohmann_json::nlohmann_json hasel_test_support hasel_recording
  LABELS integration)
target_compile_definitions(health_integration_tests PRIVATE HASEL_CLI_EXE="$<TARGET_FILE:hasel>")
add_dependencies(health_integration_tests hasel recorder reference_generator sensor_acquisition
  controller amplifier_output plant_simulator)
