# bench_fleet: N = 1, 4, 16 actuators served by one process per service (issue 5 section 5),
# in lockstep (cycles/s, per-cycle wall p50/p99) and at 1 kHz real time (loop latency p99,
# deadline misses, recorder loss by sequence gaps), against the 16-actuator target. A benchmark
# program, not a ctest: prints figures. fleet_run.hpp is shared with tests/fleet.
add_executable(bench_fleet bench_fleet.cpp)
target_link_libraries(bench_fleet PRIVATE hasel_service hasel_control_sim hasel_recording hasel_deploy nlohmann_json::nlohmann_json
  CLI11::CLI11)
target_compile_definitions(bench_fleet PRIVATE HASEL_SOURCE_DIR="${HASEL_SOURCE_DIR}")
# The executables fleet_run.hpp's built_executables() names, for `target` (bench_fleet and
# tests/fleet): HASEL_<PROGRAM>_EXE of the five services, the recorder and hasel.
function(hasel_fleet_executables target)
  foreach(exe reference_generator sensor_acquisition controller amplifier_output plant_simulator
              recorder hasel)
    string(TOUPPER ${exe} EXE)
    target_compile_definitions(${target} PRIVATE HASEL_${EXE}_EXE="$<TARGET_FILE:${exe}>")
    add_dependencies(${target} ${exe})
  endforeach()
endfunction()
hasel_fleet_executables(bench_fleet)
