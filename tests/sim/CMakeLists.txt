hasel_add_gtest(test_sim SOURCES simulator_test.cpp static_curves_test.cpp input_signal_test.cpp
                LIBS hasel_sim hasel_model LABELS sim)
hasel_add_gtest(test_sim_effects SOURCES test_sim_effects.cpp LIBS hasel_sim hasel_model LABELS sim)
hasel_add_gtest(test_sim_tick SOURCES test_sim_tick.cpp LIBS hasel_control_sim hasel_sim hasel_model
                LABELS sim)
hasel_add_gtest(test_sim_fuzz SOURCES test_sim_fuzz.cpp LIBS hasel_sim hasel_model LABELS sim)
