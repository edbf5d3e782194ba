hasel_add_gtest(test_io SOURCES experiment_csv_test.cpp LIBS hasel_io LABELS io)
