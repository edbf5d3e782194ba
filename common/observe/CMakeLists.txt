# hasel_observe: read-only views of a running rig and of its recordings (README.md): generic
# sample -> JSON, the live state of the dashboard (pure), the read-only DDS tap, discovery of
# the participants/endpoints on a domain, and the rows of a recording for replay.
find_package(PkgConfig REQUIRED)
pkg_check_modules(HASEL_ZSTD REQUIRED IMPORTED_TARGET libzstd)
pkg_check_modules(HASEL_LZ4 REQUIRED IMPORTED_TARGET liblz4)

add_library(hasel_observe STATIC
  src/discovery.cpp
  src/live_state.cpp
  src/mcap.cpp
  src/observation.cpp
  src/recording_rows.cpp
  src/sample_json.cpp
  src/tap.cpp
)
add_library(hasel::observe ALIAS hasel_observe)
target_include_directories(hasel_observe PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(hasel_observe
  PUBLIC hasel_dds hasel_recording nlohmann_json::nlohmann_json
  PRIVATE SQLite::SQLite3 PkgConfig::HASEL_ZSTD PkgConfig::HASEL_LZ4)
