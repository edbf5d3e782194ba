# hasel_container: the registry of the services that run as components (name -> run function)
# and the container that runs several of them in one process (`hasel container`).
add_library(hasel_container STATIC registry.cpp container.cpp)
target_include_directories(hasel_container PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
target_link_libraries(hasel_container
  PUBLIC hasel_service
  PRIVATE hasel_reference_generator_service hasel_sensor_acquisition_service
          hasel_controller_service hasel_amplifier_output_service hasel_plant_simulator_service)
