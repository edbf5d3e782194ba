hasel_add_gtest(test_discrepancy
  SOURCES test_discrepancy.cpp
  LIBS hasel_discrepancy hasel_identify hasel_model hasel_io
  LABELS discrepancy)
