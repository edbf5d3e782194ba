# Across machines (issue 5 §4), emulated on one machine: two network namespaces joined by a veth
# pair, made by the test itself (needs root and iproute2; skips with a message otherwise).
# Controller side in one namespace, plant side and a recorder in the other, real time, unicast
# discovery on the veth link. Domain id 180 (the namespaces are private networks anyway).
# And three namespaces on a bridge (issue 19 section 4): two hosts each running a composed
# process for their actuators, the recorder and the dashboard on the third. Domain id 95.
hasel_add_gtest(netns_tests SERIAL
  SOURCES test_netns.cpp
  LIBS hasel_recording hasel_deploy hasel_dds nlohmann_json::nlohmann_json
  LABELS "integration;netns")
foreach(svc reference_generator sensor_acquisition controller amplifier_output plant_simulator
            recorder)
  string(TOUPPER ${svc} SVC)
  target_compile_definitions(netns_tests PRIVATE HASEL_${SVC}_EXE="$<TARGET_FILE:${svc}>")
  add_dependencies(netns_tests ${svc})
endforeach()
# hasel container and hasel dashboard (the three-host test).
target_compile_definitions(netns_tests PRIVATE HASEL_CLI_EXE="$<TARGET_FILE:hasel>")
add_dependencies(netns_tests hasel)
