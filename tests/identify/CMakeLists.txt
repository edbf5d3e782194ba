hasel_add_gtest(test_identify
  SOURCES test_identify.cpp
  LIBS hasel_identify hasel_sim hasel_model hasel_io
  LABELS identify)
