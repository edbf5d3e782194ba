# reference_generator: the node (no DDS; unit-tested in tests/services), the service library and executable.
add_library(hasel_reference_generator_node STATIC reference_generator_node.cpp)
target_include_directories(hasel_reference_generator_node PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(hasel_reference_generator_node PUBLIC hasel_control hasel_idl hasel_dds)

# The service's run function (its DDS side) as a library: linked by the executable and by
# `hasel container` (services/container), which runs several services in one process.
add_library(hasel_reference_generator_service STATIC reference_generator_dds.cpp)
target_link_libraries(hasel_reference_generator_service PUBLIC hasel_reference_generator_node hasel_service)
add_executable(reference_generator main.cpp)
target_link_libraries(reference_generator PRIVATE hasel_reference_generator_service)
