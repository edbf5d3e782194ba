hasel_add_gtest(test_model SOURCES geometry_test.cpp geometry_kinds_test.cpp capacitance_test.cpp energy_test.cpp
                model_file_test.cpp
                LIBS hasel_model Ceres::ceres LABELS model)
