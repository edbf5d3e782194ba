// common/iio against fake sysfs trees made in a temp dir: the IIO ABI's value = (raw + offset)
// * scale, per-channel and shared attributes, calibration from the configuration, errors that
// name the file, the atomic writes, and the round trip FakeDac <- SysfsDac / SysfsAdc <- FakeAdc.
#include "hasel/iio/iio.hpp"

#include <gtest/gtest.h>
#include <unistd.h>

#include <atomic>
#include <cmath>
#include <fstream>
#include <thread>

using namespace hasel::iio;

namespace {

class TempTree {
 public:
  TempTree() {
    static int n = 0;
    // tmpfs when there is one: a rename on ext4 costs ~1 ms (journal), on tmpfs ~60 us.
    std::error_code ec;
    const fs::path base =
        fs::is_directory("/dev/shm", ec) ? fs::path("/dev/shm") : fs::temp_directory_path();
    dir_ = base / ("hasel_iio_test_" + std::to_string(getpid()) + "_" + std::to_string(n++));
    fs::create_directories(dir_);
  }
  ~TempTree() {
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }
  const fs::path& dir() const { return dir_; }
  fs::path device(const std::string& name) const {
    fs::create_directories(dir_ / name);
    return dir_ / name;
  }
  static void put(const fs::path& f, const std::string& s) { std::ofstream(f) << s; }

 private:
  fs::path dir_;
};

std::string what_of(const std::function<void()>& f) {
  try {
    f();
  } catch (const IioError& e) {
    return e.what();
  }
  return "";
}

}  // namespace

TEST(Iio, AttributeNames) {
  EXPECT_EQ(attr_name(Direction::kIn, 3, "raw"), "in_voltage3_raw");
  EXPECT_EQ(attr_name(Direction::kOut, 0, "scale"), "out_voltage0_scale");
  EXPECT_EQ(attr_name(Direction::kIn, -1, "scale"), "in_voltage_scale");
}

TEST(Iio, InputValueIsRawPlusOffsetTimesScale) {
  TempTree t;
  const fs::path d = t.device("iio:device0");
  TempTree::put(d / "in_voltage0_raw", "1234\n");
  TempTree::put(d / "in_voltage0_scale", "0.5\n");
  TempTree::put(d / "in_voltage0_offset", "-34\n");
  InputChannel ch(d, {0, {}, {}});
  EXPECT_EQ(ch.read_raw(), 1234);
  EXPECT_DOUBLE_EQ(ch.read_mV(), (1234.0 - 34.0) * 0.5);
  EXPECT_DOUBLE_EQ(ch.read_V(), 0.6);
  EXPECT_EQ(ch.calibration().scale_source, (d / "in_voltage0_scale").string());
  TempTree::put(d / "in_voltage0_raw", "-200");  // re-read every time, signed codes
  EXPECT_DOUBLE_EQ(ch.read_mV(), -117.0);
}

TEST(Iio, SharedScaleAndDefaultOffset) {
  TempTree t;
  const fs::path d = t.device("iio:device1");
  TempTree::put(d / "in_voltage_scale", "0.30517578125");
  TempTree::put(d / "in_voltage2_raw", "32767");
  InputChannel ch(d, {2, {}, {}});
  EXPECT_DOUBLE_EQ(ch.read_mV(), 32767 * 0.30517578125);
  EXPECT_EQ(ch.calibration().offset, 0.0);
  EXPECT_EQ(ch.calibration().offset_source, "default");
  // A per-channel scale wins over the shared one.
  TempTree::put(d / "in_voltage2_scale", "2");
  EXPECT_DOUBLE_EQ(InputChannel(d, {2, {}, {}}).read_mV(), 65534.0);
}

TEST(Iio, CalibrationFromConfigOverridesSysfs) {
  TempTree t;
  const fs::path d = t.device("dev");
  TempTree::put(d / "in_voltage1_raw", "100");
  TempTree::put(d / "in_voltage1_scale", "1000");
  InputChannel ch(d, {1, 0.25, 4.0});
  EXPECT_DOUBLE_EQ(ch.read_mV(), 26.0);
  EXPECT_EQ(ch.calibration().scale_source, "config");
}

TEST(Iio, ErrorsNameTheFile) {
  TempTree t;
  const fs::path d = t.device("dev");
  std::string e = what_of([&] { InputChannel(t.dir() / "nope", {0, {}, {}}); });
  EXPECT_NE(e.find((t.dir() / "nope").string()), std::string::npos) << e;
  EXPECT_NE(e.find("no such IIO device"), std::string::npos) << e;

  e = what_of([&] { InputChannel(d, {0, {}, {}}); });
  EXPECT_NE(e.find((d / "in_voltage0_raw").string() + ": missing"), std::string::npos) << e;

  TempTree::put(d / "in_voltage0_raw", "5");
  e = what_of([&] { InputChannel(d, {0, {}, {}}); });
  EXPECT_NE(e.find("in_voltage0_scale: missing"), std::string::npos) << e;
  EXPECT_NE(e.find("in_voltage_scale"), std::string::npos) << e;

  TempTree::put(d / "in_voltage_scale", "abc");
  e = what_of([&] { InputChannel(d, {0, {}, {}}); });
  EXPECT_NE(e.find((d / "in_voltage_scale").string() + ": not a number: 'abc'"), std::string::npos)
      << e;

  TempTree::put(d / "in_voltage_scale", "0");
  e = what_of([&] { InputChannel(d, {0, {}, {}}); });
  EXPECT_NE(e.find("scale must be > 0"), std::string::npos) << e;

  TempTree::put(d / "in_voltage_scale", "1");
  TempTree::put(d / "in_voltage0_raw", "12x");
  e = what_of([&] { InputChannel(d, {0, {}, {}}); });
  EXPECT_NE(e.find((d / "in_voltage0_raw").string() + ": not an integer: '12x'"), std::string::npos)
      << e;

  e = what_of([&] { OutputChannel(d, {0, {}, {}}, 0, 10); });
  EXPECT_NE(e.find((d / "out_voltage0_raw").string() + ": missing"), std::string::npos) << e;
}

TEST(Iio, MissingFilesListsWhatIsAbsent) {
  TempTree t;
  AdcConfig a;
  a.device = t.dir() / "adc";
  ASSERT_EQ(missing_files(a), std::vector<fs::path>{a.device});
  FakeAdc adc(a.device, {0, 1}, 0.3);
  const auto m = missing_files(a);
  ASSERT_EQ(m.size(), 1u);
  EXPECT_EQ(m[0], a.device / "in_voltage2_raw");
  DacConfig dc;
  dc.device = t.dir() / "dac";
  FakeDac dac(dc.device, 0, 0.15);
  EXPECT_TRUE(missing_files(dc).empty());
}

TEST(Iio, OutputQuantisesAndClampsToTheCodeRange) {
  TempTree t;
  const fs::path d = t.device("dac");
  FakeDac fake(d, 0, 10000.0 / 65536.0);
  DacConfig c;
  c.device = d;
  SysfsDac dac(c);
  const double lsb = 10.0 / 65536.0;
  EXPECT_NEAR(dac.write(2.5), 2.5, lsb / 2);
  EXPECT_EQ(fake.get_raw(), 16384);
  EXPECT_NEAR(fake.get_V(), 2.5, 1e-12);
  EXPECT_EQ(dac.write(-1.0), 0.0);
  EXPECT_EQ(fake.get_raw(), 0);
  EXPECT_NEAR(dac.write(11.0), 65535 * lsb, 1e-12);
  EXPECT_EQ(fake.get_raw(), 65535);
  EXPECT_EQ(dac.write(std::nan("")), 0.0);  // a non-finite command is 0 V
  // Every value in range round-trips within half an LSB.
  for (double v = 0; v <= 9.99; v += 0.37) {
    const double out = dac.write(v);
    EXPECT_NEAR(out, v, lsb / 2 + 1e-12);
    EXPECT_DOUBLE_EQ(fake.get_V(), out);
  }
}

TEST(Iio, FakeAdcToSysfsAdcRoundTripIsExactOnTheGrid) {
  TempTree t;
  const fs::path d = t.dir() / "iio:device0";
  const double scale = 20000.0 / 65536.0;  // 16 bits over +-10 V
  FakeAdc fake(d, {0, 1, 2}, scale);
  AdcConfig c;
  c.device = d;
  SysfsAdc adc(c);
  const double lsb = 20.0 / 65536.0;
  for (int k : {-32768, -1, 0, 1, 12345, 32767}) {
    fake.set_V(0, k * lsb);
    fake.set_V(1, -k * lsb);
    fake.set_raw(2, k);
    const AdcVolts v = adc.read();
    EXPECT_EQ(v.laser_V, k * lsb) << k;  // exact: powers of two
    EXPECT_EQ(v.current_monitor_V, -k * lsb) << k;
    EXPECT_EQ(v.voltage_monitor_V, k * lsb) << k;
  }
}

TEST(Iio, ConcurrentReaderNeverSeesAPartialValue) {
  TempTree t;
  const fs::path d = t.dir() / "adc";
  FakeAdc fake(d, {0}, 1.0);
  InputChannel ch(d, {0, {}, {}});
  std::atomic<bool> stop{false};
  std::thread w([&] {
    for (int i = 0; i < 2000; ++i) fake.set_raw(0, i % 2 ? 1000000007 : -7);
    stop = true;
  });
  int reads = 0;
  while (!stop) {
    const int64_t r = ch.read_raw();  // throws on a torn or empty file
    ASSERT_TRUE(r == 1000000007 || r == -7 || r == 0) << r;
    ++reads;
  }
  w.join();
  EXPECT_GT(reads, 0);
  // No temp files left behind.
  for (const auto& e : fs::directory_iterator(d)) {
    EXPECT_EQ(e.path().filename().string().find(".tmp."), std::string::npos) << e.path();
  }
}

TEST(Iio, RealSysfsIsDetected) {
  EXPECT_FALSE(on_sysfs(fs::temp_directory_path()));
  if (fs::exists("/sys/bus")) {
    EXPECT_TRUE(on_sysfs("/sys/bus"));
  }
  EXPECT_NE(what_of([] { FakeAdc("/sys/bus/iio_fake_should_not_exist", {0}, 1.0); }), "");
}
