hasel_add_gtest(control_unit_tests
  SOURCES test_reference.cpp test_controller.cpp test_estimator.cpp test_config_files.cpp
  LIBS hasel_control_sim
  LABELS control)
hasel_add_gtest(control_acceptance_tests
  SOURCES test_closed_loop.cpp test_tune.cpp
  LIBS hasel_control_sim
  LABELS control)
