// The device backend key and the `iio` section (common/service/iio_config.hpp): defaults,
// paths relative to iio.root, HASEL_IIO_ROOT, and errors naming the file and the key.
#include <gtest/gtest.h>
#include <stdlib.h>

#include <fstream>

#include "hasel/service/iio_config.hpp"

using namespace hasel::service;

namespace {
Config config_of(const std::string& name, const std::string& text) {
  const std::string p = ::testing::TempDir() + "/" + name;
  std::ofstream(p) << text;
  return Config::load(p);
}

std::string error_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "";
}
}  // namespace

TEST(IioConfig, DefaultsAreTheSysfsDevices) {
  unsetenv(kIioRootEnv);
  const Config c = config_of("iio_default.json", R"({"sensor_acquisition": {}})");
  EXPECT_EQ(device_backend(c.section("sensor_acquisition")), DeviceBackend::kDds);
  const IioSettings s = parse_iio(c);
  EXPECT_EQ(s.root, "/sys/bus/iio/devices");
  EXPECT_EQ(s.adc.device, "/sys/bus/iio/devices/iio:device0");
  EXPECT_EQ(s.adc.laser.channel, 0);
  EXPECT_EQ(s.adc.current.channel, 1);
  EXPECT_EQ(s.adc.voltage.channel, 2);
  EXPECT_FALSE(s.adc.laser.scale_mV.has_value());
  EXPECT_EQ(s.dac.device, "/sys/bus/iio/devices/iio:device1");
  EXPECT_EQ(s.dac.max_raw, 65535);
}

TEST(IioConfig, ChannelsCalibrationRootAndEnvironment) {
  unsetenv(kIioRootEnv);
  const Config c = config_of("iio_full.json", R"({
    "amplifier_output": {"device": "iio"},
    "iio": {"root": "/tmp/tree", "adc": {"device": "adc0", "laser": {"channel": 5, "scale_mV": 0.5, "offset": -3},
                                          "current": {"channel": 6}, "voltage": {"channel": 7}},
            "dac": {"device": "/abs/dac", "channel": 2, "max_raw": 4095, "scale_mV": 2.5}}})");
  EXPECT_EQ(device_backend(c.section("amplifier_output")), DeviceBackend::kIio);
  IioSettings s = parse_iio(c);
  EXPECT_EQ(s.adc.device, "/tmp/tree/adc0");
  EXPECT_EQ(s.adc.laser.channel, 5);
  EXPECT_EQ(*s.adc.laser.scale_mV, 0.5);
  EXPECT_EQ(*s.adc.laser.offset, -3);
  EXPECT_EQ(s.dac.device, "/abs/dac");
  EXPECT_EQ(s.dac.channel.channel, 2);
  EXPECT_EQ(s.dac.max_raw, 4095);
  setenv(kIioRootEnv, "/dev/shm/other", 1);
  s = parse_iio(c);
  EXPECT_EQ(s.root_source, kIioRootEnv);
  EXPECT_EQ(s.adc.device, "/dev/shm/other/adc0");
  unsetenv(kIioRootEnv);
}

TEST(IioConfig, ErrorsNameFileAndKey) {
  const Config bad = config_of("iio_bad.json", R"({
    "sensor_acquisition": {"device": "usb"},
    "plant_simulator": {"device": "shadow"},
    "a": {"iio": {"adc": {"laser": {"chanel": 1}}}},
    "b": {"iio": {"adc": {"laser": {"channel": 1}}}},
    "c": {"iio": {"dac": {"min_raw": 10, "max_raw": 10}}},
    "d": {"iio": {"adc": {"laser": {"channel": 0, "scale_mV": 0}}}}})");
  std::string e = error_of([&] { device_backend(bad.section("sensor_acquisition")); });
  EXPECT_NE(
      e.find("iio_bad.json: sensor_acquisition.device: expected \"dds\" or \"iio\", got \"usb\""),
      std::string::npos)
      << e;
  e = error_of([&] { device_backend(bad.section("plant_simulator")); });
  EXPECT_NE(e.find("plant_simulator.device"), std::string::npos) << e;  // shadow only where allowed
  EXPECT_EQ(device_backend(bad.section("plant_simulator"), true), DeviceBackend::kShadow);
  e = error_of([&] { parse_iio(bad.section("a")); });
  EXPECT_NE(e.find("a.iio.adc.laser.chanel: unknown key"), std::string::npos) << e;
  e = error_of([&] { parse_iio(bad.section("b")); });
  EXPECT_NE(e.find("b.iio.adc.laser"), std::string::npos) << e;
  EXPECT_NE(e.find("three different channels"), std::string::npos) << e;
  e = error_of([&] { parse_iio(bad.section("c")); });
  EXPECT_NE(e.find("c.iio.dac.max_raw: must be > min_raw"), std::string::npos) << e;
  e = error_of([&] { parse_iio(bad.section("d")); });
  EXPECT_NE(e.find("d.iio.adc.laser.scale_mV"), std::string::npos) << e;
}
