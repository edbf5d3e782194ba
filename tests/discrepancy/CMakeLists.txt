hasel_add_gtest(test_discrepancy
  SOURCES test_discrepancy.cpp
  LIBS hasel_discrepancy hasel_identify hasel_model hasel_io
  LABELS discrepancy)
hasel_add_gtest(test_effects_catalogue
  SOURCES test_effects_catalogue.cpp
  LIBS hasel_discrepancy hasel_identify hasel_model hasel_io
  LABELS discrepancy)
# Header-only use of the augmented integrator (and the CVODE simulator it is compared with).
hasel_add_gtest(test_effects_model
  SOURCES test_effects_model.cpp
  LIBS hasel_identify hasel_sim hasel_model
  LABELS discrepancy)
target_include_directories(test_effects_model PRIVATE ${CMAKE_SOURCE_DIR}/common/discrepancy/include)
# Workflow: fit rate, residual tests, load events, ambiguous verdict, and the CLI (runs the
# hasel binary on temporary CSVs; built by the full build, skipped when absent).
hasel_add_gtest(test_diagnose_workflow
  SOURCES test_diagnose_workflow.cpp
  LIBS hasel_discrepancy hasel_identify hasel_model hasel_io
  LABELS discrepancy)
if(TARGET hasel)
  target_compile_definitions(test_diagnose_workflow PRIVATE HASEL_CLI="$<TARGET_FILE:hasel>")
endif()
# The workflow's stages one by one (stages.hpp).
hasel_add_gtest(test_stages
  SOURCES test_stages.cpp
  LIBS hasel_discrepancy hasel_identify hasel_model hasel_io
  LABELS discrepancy)
# Every channel votes; the output effects (baseline drift, current offset, dielectric
# absorption) hidden in other forms; retention from the CVODE simulator not named as creep.
hasel_add_gtest(test_channels
  SOURCES test_channels.cpp
  LIBS hasel_discrepancy hasel_identify hasel_sim hasel_model hasel_io
  LABELS discrepancy)
# Practical significance, bounds, the remainder once named; effect-free records of the CVODE
# simulator with an ADC's quantisation.
hasel_add_gtest(test_significance
  SOURCES test_significance.cpp
  LIBS hasel_discrepancy hasel_identify hasel_sim hasel_model hasel_io
  LABELS discrepancy)
# Records with lost rows: gaps filled and masked, or split (gaps.hpp).
hasel_add_gtest(test_gaps
  SOURCES test_gaps.cpp
  LIBS hasel_discrepancy hasel_identify hasel_model hasel_io
  LABELS discrepancy)
# hasel experiment's record (closed loop, Fig. 8): interval-mean current, held V, no discrepancy.
hasel_add_gtest(test_experiment_record
  SOURCES test_experiment_record.cpp
  LIBS hasel_discrepancy hasel_control_sim hasel_identify hasel_model hasel_io
  LABELS discrepancy)
