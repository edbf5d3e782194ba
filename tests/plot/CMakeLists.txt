# Tests of common/plot and of the figures `hasel plot` draws (label `plot`): each figure is
# rendered, then read back (PNG size and dimensions, pixels of each curve's colour, SVG text).
hasel_add_gtest(hasel_plot_tests
  SOURCES plot_test.cpp figures_test.cpp
  LIBS hasel_plot hasel_figures hasel_control_sim hasel_io
  LABELS plot)
target_compile_definitions(hasel_plot_tests PRIVATE HASEL_CLI_EXE="$<TARGET_FILE:hasel>")
add_dependencies(hasel_plot_tests hasel)
