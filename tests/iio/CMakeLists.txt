# common/iio against fake sysfs trees in temp dirs (label iio). No DDS, no hardware.
hasel_add_gtest(iio_tests SOURCES iio_test.cpp LIBS hasel_iio Threads::Threads LABELS iio)
