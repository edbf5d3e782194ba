# sensor_acquisition: the node (no DDS; unit-tested in tests/services) and the service executable.
add_library(hasel_sensor_acquisition_node STATIC sensor_acquisition_node.cpp)
target_include_directories(hasel_sensor_acquisition_node PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(hasel_sensor_acquisition_node PUBLIC hasel_control hasel_idl hasel_dds hasel_service)

add_executable(sensor_acquisition main.cpp sensor_acquisition_dds.cpp)
target_link_libraries(sensor_acquisition PRIVATE hasel_sensor_acquisition_node hasel_service)
