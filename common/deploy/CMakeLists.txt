# hasel_deploy: deployment files (deploy/deployments/*.json) -> a process plan, the
# docker-compose file and Cyclone XML generated from it, and the child-process helpers shared by
# `hasel launch` and `hasel rig`. No DDS: only files, strings and processes.
add_library(hasel_deploy STATIC
  src/compose.cpp
  src/data_dir.cpp
  src/deployment.cpp
  src/plan.cpp
  src/health.cpp
  src/realtime.cpp
  src/process.cpp
)
target_include_directories(hasel_deploy PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(hasel_deploy PUBLIC nlohmann_json::nlohmann_json)
