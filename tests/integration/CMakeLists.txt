# Multi-process tests: the five services over Cyclone DDS on loopback (label integration).
# Domain ids 150-199 belong to this suite (see test_rig.cpp).
hasel_add_gtest(integration_tests SERIAL
  SOURCES test_rig.cpp
  LIBS hasel_service hasel_control_sim
  LABELS integration)
foreach(svc reference_generator sensor_acquisition controller amplifier_output plant_simulator)
  string(TOUPPER ${svc} SVC)
  target_compile_definitions(integration_tests PRIVATE HASEL_${SVC}_EXE="$<TARGET_FILE:${svc}>")
  add_dependencies(integration_tests ${svc})
endforeach()
