#include <cmath>
#include <sstream>

#include "hasel/iio/iio.hpp"

namespace hasel::iio {

namespace {
std::string number(double x) {
  std::ostringstream s;
  s.precision(17);
  s << x;
  return s.str();
}

void make_device_dir(const fs::path& dir, const std::string& name) {
  std::error_code ec;
  fs::create_directories(dir, ec);
  if (ec) throw IioError(dir.string() + ": cannot create fake IIO device: " + ec.message());
  if (on_sysfs(dir)) throw IioError(dir.string() + ": refusing to emulate a device on sysfs");
  write_attr(dir / "name", name);
}
}  // namespace

FakeAdc::FakeAdc(const fs::path& dir, const std::vector<int>& channels, double scale_mV,
                 double offset, std::string name)
    : dir_(dir), scale_mV_(scale_mV), offset_(offset) {
  if (!(scale_mV > 0)) throw IioError(dir.string() + ": fake ADC scale must be > 0");
  make_device_dir(dir, name);
  write_attr(dir / attr_name(Direction::kIn, -1, "scale"), number(scale_mV));
  for (int ch : channels) {
    write_attr(dir / attr_name(Direction::kIn, ch, "offset"), number(offset));
    set_raw(ch, 0);
  }
}

int64_t FakeAdc::set_V(int channel, double volts) const {
  const int64_t raw = std::isfinite(volts) ? std::llround(volts * 1e3 / scale_mV_ - offset_) : 0;
  set_raw(channel, raw);
  return raw;
}

void FakeAdc::set_raw(int channel, int64_t raw) const {
  write_attr(dir_ / attr_name(Direction::kIn, channel, "raw"), std::to_string(raw));
}

FakeDac::FakeDac(const fs::path& dir, int channel, double scale_mV, std::string name)
    : dir_(dir), channel_(channel), scale_mV_(scale_mV) {
  if (!(scale_mV > 0)) throw IioError(dir.string() + ": fake DAC scale must be > 0");
  make_device_dir(dir, name);
  write_attr(dir / attr_name(Direction::kOut, channel, "scale"), number(scale_mV));
  write_attr(dir / attr_name(Direction::kOut, channel, "raw"), "0");
}

int64_t FakeDac::get_raw() const {
  return read_integer(dir_ / attr_name(Direction::kOut, channel_, "raw"));
}

}  // namespace hasel::iio
