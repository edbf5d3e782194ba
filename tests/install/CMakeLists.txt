# The installed tree (label install): `cmake --install` into a temporary prefix, the prefix moved
# elsewhere, then `hasel rig --duration 1` run from another directory; --version, --help
# defaults and exit codes of `hasel`. Domain id 220 belongs to this suite, loopback only.
hasel_add_gtest(install_tests SERIAL
  SOURCES test_install.cpp
  LIBS nlohmann_json::nlohmann_json
  LABELS "install;integration")
target_compile_definitions(install_tests PRIVATE
  HASEL_CMAKE_COMMAND="${CMAKE_COMMAND}" HASEL_BINARY_DIR="${CMAKE_BINARY_DIR}"
  HASEL_CLI_EXE="$<TARGET_FILE:hasel>")
add_dependencies(install_tests hasel recorder reference_generator sensor_acquisition controller
  amplifier_output plant_simulator)
