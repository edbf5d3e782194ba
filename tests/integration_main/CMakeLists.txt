# The main job end to end: `hasel rig` (recorder + five services over loopback DDS), its CSV
# export and metrics vs the in-process run_closed_loop (label integration, domain ids 190-199).
hasel_add_gtest(integration_main_tests SERIAL
  SOURCES test_main_job.cpp
  LIBS hasel_control_sim hasel_io hasel_recording hasel_plot hasel_test_support
  LABELS integration)
target_compile_definitions(integration_main_tests PRIVATE HASEL_CLI_EXE="$<TARGET_FILE:hasel>")
add_dependencies(integration_main_tests hasel recorder reference_generator sensor_acquisition
  controller amplifier_output plant_simulator)
