# recorder service: the node (no DDS) and the DDS loop are a library so tests link them.
add_library(hasel_recorder_node STATIC recorder_node.cpp recorder_dds.cpp
  observation_publisher.cpp)
target_include_directories(hasel_recorder_node PUBLIC ${CMAKE_CURRENT_SOURCE_DIR})
target_link_libraries(hasel_recorder_node PUBLIC hasel_recording hasel_dds hasel_observe
  nlohmann_json::nlohmann_json)

add_executable(recorder main.cpp)
target_link_libraries(recorder PRIVATE hasel_recorder_node hasel_service CLI11::CLI11)
