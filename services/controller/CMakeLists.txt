# controller: the node (no DDS; unit-tested in tests/services) and the service executable.
add_library(hasel_controller_node STATIC controller_node.cpp)
target_include_directories(hasel_controller_node PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(hasel_controller_node PUBLIC hasel_control hasel_idl hasel_dds)

add_executable(controller main.cpp controller_dds.cpp)
target_link_libraries(controller PRIVATE hasel_controller_node hasel_service)
