# Tests of common/recording and services/recorder (label `recording`). Loopback only; domain
# ids 200-219 (map in test_support.hpp).
hasel_add_gtest(hasel_recording_tests
  SOURCES
    export_test.cpp
    format_test.cpp
    recorder_test.cpp
  LIBS hasel_recorder_node hasel_recording hasel_io hasel_dds SQLite::SQLite3
  LABELS recording
)
add_dependencies(hasel_recording_tests recorder)
target_compile_definitions(hasel_recording_tests PRIVATE HASEL_RECORDER_EXE="$<TARGET_FILE:recorder>")
