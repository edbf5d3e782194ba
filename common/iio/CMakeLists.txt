# hasel_iio: Linux Industrial I/O sysfs channels (pure: std::filesystem only, no DDS, no
# config files). The services use it through the AdcPort / DacPort interfaces; the plant
# simulator's iio mode plays the hardware side with FakeAdc / FakeDac.
add_library(hasel_iio src/sysfs.cpp src/channels.cpp src/fake_device.cpp)
target_include_directories(hasel_iio PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include)
