# amplifier_output: the node (no DDS; unit-tested in tests/services) and the service executable.
add_library(hasel_amplifier_output_node STATIC amplifier_output_node.cpp)
target_include_directories(hasel_amplifier_output_node PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(hasel_amplifier_output_node PUBLIC hasel_control hasel_idl hasel_dds)

add_executable(amplifier_output main.cpp amplifier_output_dds.cpp)
target_link_libraries(amplifier_output PRIVATE hasel_amplifier_output_node hasel_service)
