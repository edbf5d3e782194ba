# controller: the node (no DDS; unit-tested in tests/services), the service library and executable.
add_library(hasel_controller_node STATIC controller_node.cpp)
target_include_directories(hasel_controller_node PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(hasel_controller_node PUBLIC hasel_control hasel_idl hasel_dds)

# The service's run function (its DDS side) as a library: linked by the executable and by
# `hasel container` (services/container), which runs several services in one process.
add_library(hasel_controller_service STATIC controller_dds.cpp)
target_link_libraries(hasel_controller_service PUBLIC hasel_controller_node hasel_service)
add_executable(controller main.cpp)
target_link_libraries(controller PRIVATE hasel_controller_service)
