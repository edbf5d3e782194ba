# hasel_control: pure control laws, estimators, references and the node-style API (model only,
# no DDS). hasel_control_sim: the in-process closed loop, metrics, files and tuning on top of
# the simulator.
add_library(hasel_control src/controller.cpp src/estimator.cpp src/reference.cpp src/nodes.cpp)
target_include_directories(hasel_control PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(hasel_control PUBLIC hasel_model nlohmann_json::nlohmann_json)

add_library(hasel_control_sim src/closed_loop.cpp src/metrics.cpp src/config_files.cpp
  src/tune.cpp)
target_include_directories(hasel_control_sim PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(hasel_control_sim PUBLIC hasel_control hasel_sim hasel_io hasel_model
  Eigen3::Eigen Threads::Threads)

