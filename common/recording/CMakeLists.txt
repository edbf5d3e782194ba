# hasel_recording: the recording format (SQLite, WAL), writer, reader, loss accounting and
# export to the experiment CSV. The SQLite part takes generic rows (schema.hpp); only
# rig_topics.cpp and export.cpp know the rig's DDS types (privately).
add_library(hasel_recording STATIC
  src/attachments.cpp
  src/export.cpp
  src/loss.cpp
  src/reader.cpp
  src/rig_topics.cpp
  src/schema.cpp
  src/segments.cpp
  src/writer.cpp
)
add_library(hasel::recording ALIAS hasel_recording)
target_include_directories(hasel_recording PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(hasel_recording
  PUBLIC hasel_io
  PRIVATE hasel_dds hasel_version SQLite::SQLite3 nlohmann_json::nlohmann_json)
set_target_properties(hasel_recording PROPERTIES POSITION_INDEPENDENT_CODE ON)
