add_library(hasel_io src/experiment_csv.cpp)
target_include_directories(hasel_io PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(hasel_io PUBLIC nlohmann_json::nlohmann_json)

# hasel::version() (hasel/version.hpp): git describe of the source, recomputed at every build
# (version.cpp is rewritten only when it changes); "<project version>-nogit" outside a git
# checkout. Used by `hasel --version` and stored in every recording.
set(HASEL_VERSION_CPP ${CMAKE_CURRENT_BINARY_DIR}/generated/version.cpp)
add_custom_target(hasel_version_source
  COMMAND ${CMAKE_COMMAND} -DSRC=${PROJECT_SOURCE_DIR} -DOUT=${HASEL_VERSION_CPP}
          -DFALLBACK=${PROJECT_VERSION}-nogit -P ${PROJECT_SOURCE_DIR}/cmake/hasel_version.cmake
  BYPRODUCTS ${HASEL_VERSION_CPP}
  COMMENT "hasel version: git describe")
add_library(hasel_version STATIC ${HASEL_VERSION_CPP})
add_dependencies(hasel_version hasel_version_source)
target_include_directories(hasel_version PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
set_target_properties(hasel_version PROPERTIES POSITION_INDEPENDENT_CODE ON)
