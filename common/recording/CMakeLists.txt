# hasel_recording: the recording format (SQLite, WAL), writer, reader, loss accounting and
# export to the experiment CSV. The SQLite part takes generic rows (schema.hpp); only
# rig_topics.cpp and export.cpp know the rig's DDS types (privately).
# The project version (git describe) stored in every recording: regenerated at each build.
set(HASEL_VERSION_HEADER ${CMAKE_CURRENT_BINARY_DIR}/generated/hasel/recording/version.hpp)
add_custom_target(hasel_version
  COMMAND ${CMAKE_COMMAND} -DSRC=${HASEL_SOURCE_DIR} -DOUT=${HASEL_VERSION_HEADER}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/version.cmake
  BYPRODUCTS ${HASEL_VERSION_HEADER}
  COMMENT "hasel version (git describe)")
add_library(hasel_recording STATIC
  src/attachments.cpp
  src/export.cpp
  src/loss.cpp
  src/reader.cpp
  src/rig_topics.cpp
  src/schema.cpp
  src/writer.cpp
)
add_library(hasel::recording ALIAS hasel_recording)
target_include_directories(hasel_recording PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include
  PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/generated)
add_dependencies(hasel_recording hasel_version)
target_link_libraries(hasel_recording
  PUBLIC hasel_io
  PRIVATE hasel_dds SQLite::SQLite3 nlohmann_json::nlohmann_json)
set_target_properties(hasel_recording PROPERTIES POSITION_INDEPENDENT_CODE ON)
