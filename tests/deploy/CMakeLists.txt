# Deployments (label deploy): deployment files and their errors, the committed compose files
# (up to date, in agreement with `hasel launch --dry-run`, valid for docker-compose), and
# `hasel launch` end to end. Domain ids 160-169 belong to this suite, loopback only.
set(HASEL_DEPLOY_SERVICES recorder reference_generator sensor_acquisition controller
  amplifier_output plant_simulator)

hasel_add_gtest(deploy_tests
  SOURCES test_deployment.cpp test_compose.cpp
  LIBS hasel_deploy hasel_dds hasel_test_support
  LABELS deploy)
target_compile_definitions(deploy_tests PRIVATE HASEL_CLI_EXE="$<TARGET_FILE:hasel>")
add_dependencies(deploy_tests hasel)

hasel_add_gtest(deploy_launch_tests SERIAL
  SOURCES test_launch.cpp
  LIBS hasel_deploy hasel_test_support
  LABELS "deploy;integration")
target_compile_definitions(deploy_launch_tests PRIVATE HASEL_CLI_EXE="$<TARGET_FILE:hasel>"
  HASEL_SERVICES_DIR="${CMAKE_BINARY_DIR}/services")
add_dependencies(deploy_launch_tests hasel ${HASEL_DEPLOY_SERVICES})
# The recording's part of the run health verdict (tools/hasel run_health.*), no DDS traffic.
hasel_add_gtest(run_health_tests
  SOURCES test_run_health.cpp
  LIBS hasel_run_health hasel_recording hasel_dds
  LABELS deploy)
