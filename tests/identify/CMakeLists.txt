hasel_add_gtest(test_identify
  SOURCES test_identify.cpp
  LIBS hasel_identify hasel_sim hasel_model hasel_io
  LABELS identify)

hasel_add_gtest(test_identify_cli
  SOURCES test_identify_cli.cpp
  LABELS identify)
target_compile_definitions(test_identify_cli PRIVATE HASEL_CLI_EXE="$<TARGET_FILE:hasel>")
add_dependencies(test_identify_cli hasel)
