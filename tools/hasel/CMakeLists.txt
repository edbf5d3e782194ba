# The figures of the tool (plot_figures.*): a library so tests/plot can render them directly.
add_library(hasel_figures STATIC plot_figures.cpp run_dir.cpp)
target_include_directories(hasel_figures PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(hasel_figures PUBLIC hasel_plot hasel_control_sim hasel_identify hasel_io hasel_model)

# A run's health verdict: the recording's part (run_health.*), shared by rig and launch, and
# launch's verdict over its processes' logs (launch_verdict.*).
add_library(hasel_run_health STATIC run_health.cpp launch_verdict.cpp)
target_include_directories(hasel_run_health PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(hasel_run_health PUBLIC hasel_figures hasel_recording hasel_deploy hasel_dds)

# `hasel` sub-command sources: every cmd_*.cpp in this folder.
file(GLOB HASEL_CLI_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cmd_*.cpp)

add_executable(hasel main.cpp ${HASEL_CLI_SOURCES})
target_link_libraries(hasel PRIVATE hasel_run_health hasel_figures hasel_plot hasel_control_sim hasel_identify hasel_discrepancy hasel_sim hasel_io
  hasel_model hasel_recording hasel_deploy hasel_dashboard hasel_observe hasel_dds hasel_container hasel_version CLI11::CLI11)
