# hasel_service: the services' shared runtime (args, config, signals, heartbeat, statistics).
add_library(hasel_service STATIC
  src/args.cpp src/clock.cpp src/config.cpp src/cycle_done.cpp src/heartbeat.cpp src/latency_stats.cpp src/peer_monitor.cpp src/realtime.cpp
  src/run_config.cpp src/run_main.cpp src/schedule.cpp src/shell.cpp src/signals.cpp)
add_library(hasel::service ALIAS hasel_service)
target_include_directories(hasel_service PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(hasel_service PUBLIC hasel_dds hasel_control_sim hasel_iio hasel_deploy nlohmann_json::nlohmann_json
  CLI11::CLI11 Threads::Threads)
