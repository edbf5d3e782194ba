hasel_add_gtest(services_unit_tests
  SOURCES test_nodes.cpp test_runtime.cpp test_iio_config.cpp test_cycle_done.cpp test_health.cpp
  LIBS hasel_reference_generator_node hasel_sensor_acquisition_node hasel_controller_node
       hasel_amplifier_output_node hasel_plant_simulator_node hasel_service
  LABELS services)
hasel_add_gtest(test_plant_effects SOURCES test_plant_effects.cpp LIBS hasel_plant_simulator_node LABELS services)
