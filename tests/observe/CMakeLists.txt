# tests/observe: the read-only tools (label observe; DDS domain ids 223-229):
#   223 dashboard in headless Chromium against `hasel rig`   224 topics/echo/hz against a rig
#   225 replay of a recording into echo                       226 bad-input cases
#   227 MCAP export read back with @mcap/core (Node.js)      228 Foxglove bridge + @foxglove/ws-protocol
#   229 bench_dashboard's default                            47 the dashboard's e-stop button in
#                                                              headless Chromium (real-time rig)
#   86-89 the read-only tools under DDS Security (test_observer_security.cpp; wire 86 and 88,
#         the test's writers under local ids 87 and 89)
#   48-49 the dashboard's e-stop under DDS Security (wire 48, the test's reader local 49)
hasel_add_gtest(observe_unit_tests
  SOURCES test_live_state.cpp test_sample_json.cpp test_observation.cpp
  LIBS hasel_observe
  LABELS observe)

hasel_add_gtest(observe_cli_tests SERIAL
  SOURCES test_observe_cli.cpp
  LIBS hasel_observe hasel_test_support
  LABELS "observe;integration")
target_compile_definitions(observe_cli_tests PRIVATE HASEL_CLI_EXE="$<TARGET_FILE:hasel>")
add_dependencies(observe_cli_tests hasel recorder reference_generator sensor_acquisition
  controller amplifier_output plant_simulator)

hasel_add_gtest(observer_security_tests SERIAL
  SOURCES test_observer_security.cpp
  LIBS hasel_observe hasel_dashboard hasel_deploy PkgConfig::HASEL_HTTPLIB
  LABELS "observe;integration")
target_compile_definitions(observer_security_tests PRIVATE HASEL_CLI_EXE="$<TARGET_FILE:hasel>"
  HASEL_RECORDER_EXE="$<TARGET_FILE:recorder>")
add_dependencies(observer_security_tests hasel recorder)

if(HASEL_WEB_AVAILABLE)
  add_test(NAME observe.McapReadBackWithMcapCore
    COMMAND ${HASEL_NODE} --test ${CMAKE_CURRENT_SOURCE_DIR}/mcap_export.test.mjs)
  set_tests_properties(observe.McapReadBackWithMcapCore PROPERTIES
    LABELS "observe;integration" RUN_SERIAL TRUE TIMEOUT 300
    ENVIRONMENT "HASEL_CLI_EXE=$<TARGET_FILE:hasel>;HASEL_NODE_MODULES=${HASEL_WEB_NODE_DIR}/node_modules")
  find_program(HASEL_CHROMIUM_EXE chromium)
  add_test(NAME observe.FoxgloveWebSocketClient
    COMMAND ${HASEL_NODE} --experimental-websocket --test ${CMAKE_CURRENT_SOURCE_DIR}/foxglove_ws.test.mjs)
  set_tests_properties(observe.FoxgloveWebSocketClient PROPERTIES
    LABELS "observe;integration" RUN_SERIAL TRUE TIMEOUT 300
    ENVIRONMENT "HASEL_CLI_EXE=$<TARGET_FILE:hasel>;HASEL_NODE_MODULES=${HASEL_WEB_NODE_DIR}/node_modules")
  if(HASEL_CHROMIUM_EXE)
    add_test(NAME observe.DashboardInChromium
      COMMAND ${HASEL_NODE} --test ${CMAKE_CURRENT_SOURCE_DIR}/dashboard_browser.test.mjs)
    set_tests_properties(observe.DashboardInChromium PROPERTIES
      LABELS "observe;integration;browser" RUN_SERIAL TRUE TIMEOUT 300
      ENVIRONMENT "HASEL_CLI_EXE=$<TARGET_FILE:hasel>;HASEL_NODE_MODULES=${HASEL_WEB_NODE_DIR}/node_modules;HASEL_ARTIFACT_DIR=${CMAKE_BINARY_DIR}/test-artifacts/observe;HASEL_CHROMIUM=${HASEL_CHROMIUM_EXE}")
    add_test(NAME observe.DashboardEStopButtonInChromium
      COMMAND ${HASEL_NODE} --test ${CMAKE_CURRENT_SOURCE_DIR}/dashboard_estop.test.mjs)
    set_tests_properties(observe.DashboardEStopButtonInChromium PROPERTIES
      LABELS "observe;integration;browser" RUN_SERIAL TRUE TIMEOUT 300
      ENVIRONMENT "HASEL_CLI_EXE=$<TARGET_FILE:hasel>;HASEL_NODE_MODULES=${HASEL_WEB_NODE_DIR}/node_modules;HASEL_ARTIFACT_DIR=${CMAKE_BINARY_DIR}/test-artifacts/observe;HASEL_CHROMIUM=${HASEL_CHROMIUM_EXE};HASEL_RIG_CONFIG=${HASEL_SOURCE_DIR}/deploy/services/rig_realtime.json")
  else()
    message(WARNING "chromium not found: observe.DashboardInChromium and "
                    "observe.DashboardEStopButtonInChromium are not registered")
  endif()
endif()
