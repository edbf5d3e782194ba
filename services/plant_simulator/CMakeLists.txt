# plant_simulator: the node (no DDS; unit-tested in tests/services), the service library and executable.
add_library(hasel_plant_simulator_node STATIC plant_simulator_node.cpp)
target_include_directories(hasel_plant_simulator_node PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(hasel_plant_simulator_node PUBLIC hasel_control_sim hasel_idl hasel_dds)
# The sensors' Calibration type comes from the service runtime (common/service).
target_link_libraries(hasel_plant_simulator_node PUBLIC hasel_service)
# The service's run function (its DDS side) as a library: linked by the executable and by
# `hasel container` (services/container), which runs several services in one process.
add_library(hasel_plant_simulator_service STATIC plant_simulator_dds.cpp)
target_link_libraries(hasel_plant_simulator_service PUBLIC hasel_plant_simulator_node hasel_service)
add_executable(plant_simulator main.cpp)
target_link_libraries(plant_simulator PRIVATE hasel_plant_simulator_service)
