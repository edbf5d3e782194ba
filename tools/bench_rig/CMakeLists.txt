# bench_rig: ddsperf ping/pong one-way latency on the project's loopback Cyclone configuration
# vs the lockstep rig (cycles/s, per-hop latency from the DDS source timestamps) and the real-
# time rig at 1 kHz (sensor -> DAC latency). A benchmark program, not a ctest: prints figures.
add_executable(bench_rig bench_rig.cpp pingpong.cpp lockstep.cpp security_cost.cpp host_stalls.cpp)
target_link_libraries(bench_rig PRIVATE hasel_service hasel_dds hasel_deploy nlohmann_json::nlohmann_json)
target_compile_definitions(bench_rig PRIVATE HASEL_SOURCE_DIR="${HASEL_SOURCE_DIR}")
foreach(svc reference_generator sensor_acquisition controller amplifier_output plant_simulator)
  string(TOUPPER ${svc} SVC)
  target_compile_definitions(bench_rig PRIVATE HASEL_${SVC}_EXE="$<TARGET_FILE:${svc}>")
  add_dependencies(bench_rig ${svc})
endforeach()
# --security-compare makes its material with `hasel security init`.
# and [4] (--container-runs) runs the same rig composed in one `hasel container` process.
target_compile_definitions(bench_rig PRIVATE HASEL_CLI_EXE="$<TARGET_FILE:hasel>")
add_dependencies(bench_rig hasel)
