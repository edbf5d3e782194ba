add_library(hasel_sim src/simulator.cpp src/cvode_stepper.cpp src/rosenbrock_stepper.cpp
  src/input_signal.cpp src/open_loop.cpp)
target_include_directories(hasel_sim PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(hasel_sim PUBLIC hasel_model hasel_io Eigen3::Eigen
  PRIVATE SUNDIALS::cvode_shared SUNDIALS::nvecserial_shared SUNDIALS::sunlinsoldense_shared
          SUNDIALS::sunmatrixdense_shared)
# ceres/jet.h is header-only; it needs Eigen and glog-free headers only.
target_include_directories(hasel_sim PRIVATE ${CERES_INCLUDE_DIRS})

add_executable(bench_sim bench/bench_sim.cpp)
target_link_libraries(bench_sim PRIVATE hasel_sim hasel_model)

# The plant tick per integrator (replays the closed loops of deploy/scenarios).
add_executable(bench_plant_tick bench/bench_plant_tick.cpp)
target_link_libraries(bench_plant_tick PRIVATE hasel_control_sim hasel_sim hasel_model)
target_compile_definitions(bench_plant_tick PRIVATE HASEL_SOURCE_DIR="${HASEL_SOURCE_DIR}")
