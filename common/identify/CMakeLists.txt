# hasel_identify: fit the model's coefficients to experiments (paper Section IV-B), Ceres.
add_library(hasel_identify src/parameters.cpp src/experiment_data.cpp src/identify.cpp
  src/electrical_port.cpp src/synthetic.cpp)
target_include_directories(hasel_identify PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(hasel_identify PUBLIC hasel_model hasel_io Ceres::ceres Eigen3::Eigen
  PRIVATE hasel_sim)

# Benchmark (prints figures; not a ctest).
add_executable(bench_identify bench/bench_identify.cpp)
target_link_libraries(bench_identify PRIVATE hasel_identify hasel_sim)
target_compile_definitions(bench_identify PRIVATE HASEL_SHARED_DIR="${HASEL_SHARED_DIR}"
  HASEL_SOURCE_DIR="${HASEL_SOURCE_DIR}")

