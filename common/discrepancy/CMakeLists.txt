# hasel_discrepancy: locate, name and add model discrepancies (catalogue of PH effects).
# The workflow's stages (include/hasel/discrepancy/stages.hpp), one file each.
add_library(hasel_discrepancy src/effects.cpp src/synthetic.cpp src/fit_rate.cpp
  src/problem.cpp src/load.cpp src/regimes.cpp src/residual_tests.cpp src/locate.cpp
  src/screen.cpp src/fit.cpp src/decide.cpp src/significance.cpp src/augment.cpp src/diagnose.cpp
  src/report.cpp src/gaps.cpp)
target_include_directories(hasel_discrepancy PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(hasel_discrepancy PUBLIC hasel_identify hasel_model hasel_io Ceres::ceres
  Eigen3::Eigen PRIVATE hasel_plot)

# Benchmark (prints figures; not a ctest).
add_executable(bench_discrepancy bench/bench_discrepancy.cpp bench/suite.cpp)
target_link_libraries(bench_discrepancy PRIVATE hasel_discrepancy)
