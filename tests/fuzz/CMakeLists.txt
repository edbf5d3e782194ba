# tests/fuzz: seeded, bounded mutations of the files the tools load (label fuzz; no DDS).
# .ci/sanitize runs it under ASan + UBSan.
hasel_add_gtest(test_loader_fuzz SOURCES test_loader_fuzz.cpp
                LIBS hasel_control_sim hasel_sim hasel_io hasel_model LABELS fuzz)
