# amplifier_output: the node (no DDS; unit-tested in tests/services), the service library and executable.
add_library(hasel_amplifier_output_node STATIC amplifier_output_node.cpp)
target_include_directories(hasel_amplifier_output_node PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(hasel_amplifier_output_node PUBLIC hasel_control hasel_idl hasel_dds)

# The service's run function (its DDS side) as a library: linked by the executable and by
# `hasel container` (services/container), which runs several services in one process.
add_library(hasel_amplifier_output_service STATIC amplifier_output_dds.cpp)
target_link_libraries(hasel_amplifier_output_service PUBLIC hasel_amplifier_output_node hasel_service)
add_executable(amplifier_output main.cpp)
target_link_libraries(amplifier_output PRIVATE hasel_amplifier_output_service)
