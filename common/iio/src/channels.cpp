#include <algorithm>
#include <cmath>

#include "hasel/iio/iio.hpp"

namespace hasel::iio {

std::string attr_name(Direction d, int channel, std::string_view what) {
  std::string s = d == Direction::kIn ? "in_voltage" : "out_voltage";
  if (channel >= 0) s += std::to_string(channel);
  s += "_";
  s += what;
  return s;
}

namespace {
// A per-channel attribute, else the shared one; nullopt if neither exists.
std::optional<fs::path> find_attr(const fs::path& dev, Direction d, int ch, std::string_view what) {
  std::error_code ec;
  const fs::path own = dev / attr_name(d, ch, what);
  if (fs::exists(own, ec)) return own;
  const fs::path shared = dev / attr_name(d, -1, what);
  if (fs::exists(shared, ec)) return shared;
  return std::nullopt;
}

void require_device(const fs::path& dev) {
  std::error_code ec;
  if (!fs::is_directory(dev, ec)) throw IioError(dev.string() + ": no such IIO device directory");
}
}  // namespace

Calibration resolve_calibration(const fs::path& dev, Direction d, const ChannelConfig& c) {
  require_device(dev);
  if (c.channel < 0)
    throw IioError(dev.string() + ": channel " + std::to_string(c.channel) + " < 0");
  Calibration cal;
  if (c.scale_mV) {
    cal.scale_mV = *c.scale_mV;
    cal.scale_source = "config";
  } else if (const auto f = find_attr(dev, d, c.channel, "scale")) {
    cal.scale_mV = read_number(*f);
    cal.scale_source = f->string();
  } else {
    throw IioError((dev / attr_name(d, c.channel, "scale")).string() + ": missing (nor " +
                   attr_name(d, -1, "scale") + "; or give scale_mV in the configuration)");
  }
  if (!(cal.scale_mV > 0) || !std::isfinite(cal.scale_mV)) {
    throw IioError(cal.scale_source + ": scale must be > 0, got " + std::to_string(cal.scale_mV));
  }
  if (c.offset) {
    cal.offset = *c.offset;
    cal.offset_source = "config";
  } else if (const auto f = find_attr(dev, d, c.channel, "offset")) {
    cal.offset = read_number(*f);
    cal.offset_source = f->string();
  } else {
    cal.offset = 0.0;
    cal.offset_source = "default";
  }
  return cal;
}

InputChannel::InputChannel(const fs::path& dev, const ChannelConfig& c)
    : raw_(dev / attr_name(Direction::kIn, c.channel, "raw")), channel_(c.channel) {
  require_device(dev);
  std::error_code ec;
  if (!fs::exists(raw_, ec))
    throw IioError(raw_.string() + ": missing (no input channel " + std::to_string(c.channel) +
                   ")");
  cal_ = resolve_calibration(dev, Direction::kIn, c);
  read_raw();  // readable now, or a clear error at start-up
}

int64_t InputChannel::read_raw() const { return read_integer(raw_); }

OutputChannel::OutputChannel(const fs::path& dev, const ChannelConfig& c, int64_t min_raw,
                             int64_t max_raw)
    : raw_(dev / attr_name(Direction::kOut, c.channel, "raw")),
      min_raw_(min_raw),
      max_raw_(max_raw) {
  require_device(dev);
  std::error_code ec;
  if (!fs::exists(raw_, ec))
    throw IioError(raw_.string() + ": missing (no output channel " + std::to_string(c.channel) +
                   ")");
  if (min_raw > max_raw) throw IioError(raw_.string() + ": min_raw > max_raw");
  cal_ = resolve_calibration(dev, Direction::kOut, c);
}

int64_t OutputChannel::raw_for_V(double volts) const {
  if (!std::isfinite(volts)) volts = 0.0;
  const double raw = std::round(volts * 1e3 / cal_.scale_mV - cal_.offset);
  const double lo = static_cast<double>(min_raw_), hi = static_cast<double>(max_raw_);
  return static_cast<int64_t>(std::clamp(raw, lo, hi));
}

double OutputChannel::write_V(double volts) const {
  const int64_t raw = raw_for_V(volts);
  write_raw(raw);
  return V_of_raw(raw);
}

void OutputChannel::write_raw(int64_t raw) const { write_attr(raw_, std::to_string(raw)); }

namespace {
void add_missing(std::vector<fs::path>& out, const fs::path& dev, Direction d,
                 const ChannelConfig& c) {
  std::error_code ec;
  const fs::path raw = dev / attr_name(d, c.channel, "raw");
  if (!fs::exists(raw, ec)) out.push_back(raw);
  if (!c.scale_mV && !fs::exists(dev / attr_name(d, c.channel, "scale"), ec) &&
      !fs::exists(dev / attr_name(d, -1, "scale"), ec)) {
    out.push_back(dev / attr_name(d, -1, "scale"));
  }
}
}  // namespace

std::vector<fs::path> missing_files(const AdcConfig& c) {
  std::vector<fs::path> out;
  std::error_code ec;
  if (!fs::is_directory(c.device, ec)) return {c.device};
  for (const ChannelConfig* ch : {&c.laser, &c.current, &c.voltage})
    add_missing(out, c.device, Direction::kIn, *ch);
  return out;
}

std::vector<fs::path> missing_files(const DacConfig& c) {
  std::vector<fs::path> out;
  std::error_code ec;
  if (!fs::is_directory(c.device, ec)) return {c.device};
  add_missing(out, c.device, Direction::kOut, c.channel);
  return out;
}

SysfsAdc::SysfsAdc(const AdcConfig& c)
    : laser_(c.device, c.laser), current_(c.device, c.current), voltage_(c.device, c.voltage) {}

AdcVolts SysfsAdc::read() { return {laser_.read_V(), current_.read_V(), voltage_.read_V()}; }

SysfsDac::SysfsDac(const DacConfig& c) : out_(c.device, c.channel, c.min_raw, c.max_raw) {}

double SysfsDac::write(double dac_V) { return out_.write_V(dac_V); }

}  // namespace hasel::iio
