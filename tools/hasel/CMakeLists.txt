# `hasel` sub-command sources: every cmd_*.cpp in this folder.
file(GLOB HASEL_CLI_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/cmd_*.cpp)
add_executable(hasel main.cpp ${HASEL_CLI_SOURCES})
target_link_libraries(hasel PRIVATE hasel_control_sim hasel_identify hasel_discrepancy hasel_sim hasel_io
  hasel_model hasel_recording hasel_deploy hasel_dashboard hasel_observe hasel_dds CLI11::CLI11)
target_compile_definitions(hasel PRIVATE HASEL_SOURCE_DIR="${HASEL_SOURCE_DIR}")
