# sensor_acquisition: the node (no DDS; unit-tested in tests/services), the service library and executable.
add_library(hasel_sensor_acquisition_node STATIC sensor_acquisition_node.cpp)
target_include_directories(hasel_sensor_acquisition_node PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(hasel_sensor_acquisition_node PUBLIC hasel_control hasel_idl hasel_dds hasel_service)

# The service's run function (its DDS side) as a library: linked by the executable and by
# `hasel container` (services/container), which runs several services in one process.
add_library(hasel_sensor_acquisition_service STATIC sensor_acquisition_dds.cpp)
target_link_libraries(hasel_sensor_acquisition_service PUBLIC hasel_sensor_acquisition_node hasel_service)
add_executable(sensor_acquisition main.cpp)
target_link_libraries(sensor_acquisition PRIVATE hasel_sensor_acquisition_service)
