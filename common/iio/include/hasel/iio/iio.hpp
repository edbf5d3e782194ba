// Linux Industrial I/O (IIO) through sysfs, as the kernel ABI documents it
// (Documentation/ABI/testing/sysfs-bus-iio):
//
//   <device>/in_voltageN_raw       integer counts of input channel N
//   <device>/in_voltageN_scale     mV per count (or the shared in_voltage_scale)
//   <device>/in_voltageN_offset    counts added before scaling (or in_voltage_offset; default 0)
//   <device>/out_voltageN_raw      counts written to output channel N
//   <device>/out_voltageN_scale    mV per count (or out_voltage_scale); offset likewise
//
//   value_mV = (raw + offset) * scale         (input and output alike)
//
// Small and pure: files and numbers only. The services see the hardware through two ports,
// AdcPort (the three analogue inputs of the rig) and DacPort (the amplifier's input), so a
// node never knows whether samples come from DDS or from sysfs. The other side of the files
// (what the hardware does) is FakeAdc / FakeDac, used by the tests and by the plant
// simulator's `iio` mode to emulate the rig on a fake tree in a temp dir.
//
// Every error is an IioError whose message names the file.
#pragma once

#include <cstdint>
#include <filesystem>
#include <optional>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

namespace hasel::iio {

namespace fs = std::filesystem;

class IioError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// ------------------------------------------------------------------------------------------
// sysfs attribute files

/// The whole content of an attribute file. Throws IioError("<file>: cannot read: ...").
std::string read_attr(const fs::path& file);
/// A number in an attribute file (surrounding white space allowed, nothing else).
double read_number(const fs::path& file);
int64_t read_integer(const fs::path& file);
/// Writes `value` followed by a newline. On sysfs (statfs f_type == SYSFS_MAGIC) the file is
/// written in place with one write() (the kernel attribute store is atomic per write); on any
/// other file system (a fake tree) it goes to a temp file in the same folder that is then
/// renamed over the target, so a concurrent reader sees the old or the new value, never a
/// partial one.
void write_attr(const fs::path& file, std::string_view value);
/// True if `path` lies on sysfs.
bool on_sysfs(const fs::path& path);

// ------------------------------------------------------------------------------------------
// Channels

enum class Direction { kIn, kOut };

/// "in_voltage3_raw", "out_voltage0_scale", "in_voltage_scale" (channel < 0: shared).
std::string attr_name(Direction d, int channel, std::string_view what);

/// Calibration of one channel: value_mV = (raw + offset) * scale_mV.
struct Calibration {
  double scale_mV = 1.0;
  double offset = 0.0;
  std::string scale_source, offset_source;  ///< the file it came from, or "config"/"default"
};

/// Which channel, and optionally its calibration from the configuration (overrides sysfs).
struct ChannelConfig {
  int channel = 0;
  std::optional<double> scale_mV;
  std::optional<double> offset;
};

/// Resolves a channel's calibration: config value, else in_voltageN_scale, else the shared
/// in_voltage_scale (a scale is required: IioError naming both files); offset likewise, with
/// default 0. Throws IioError naming the file on a missing raw file or a bad number.
Calibration resolve_calibration(const fs::path& device, Direction d, const ChannelConfig& c);

/// An input channel: reads in_voltageN_raw every time, calibration resolved once.
class InputChannel {
 public:
  InputChannel(const fs::path& device, const ChannelConfig& c);
  int64_t read_raw() const;
  double read_mV() const { return (static_cast<double>(read_raw()) + cal_.offset) * cal_.scale_mV; }
  double read_V() const { return read_mV() * 1e-3; }
  const Calibration& calibration() const { return cal_; }
  const fs::path& raw_path() const { return raw_; }
  int channel() const { return channel_; }

 private:
  fs::path raw_;
  Calibration cal_;
  int channel_;
};

/// An output channel: out_voltageN_raw = round(mV / scale - offset), clamped to
/// [min_raw, max_raw] (the converter's code range).
class OutputChannel {
 public:
  OutputChannel(const fs::path& device, const ChannelConfig& c, int64_t min_raw, int64_t max_raw);
  int64_t raw_for_V(double volts) const;
  double V_of_raw(int64_t raw) const {
    return (static_cast<double>(raw) + cal_.offset) * cal_.scale_mV * 1e-3;
  }
  /// Writes the code for `volts` (non-finite -> the code of 0 V); returns the volts it stands for.
  double write_V(double volts) const;
  void write_raw(int64_t raw) const;
  const Calibration& calibration() const { return cal_; }
  const fs::path& raw_path() const { return raw_; }

 private:
  fs::path raw_;
  Calibration cal_;
  int64_t min_raw_, max_raw_;
};

// ------------------------------------------------------------------------------------------
// Ports: the rig's device layer as the services see it

/// One reading of the rig's three analogue inputs, in volts at the converter.
struct AdcVolts {
  double laser_V = 0, current_monitor_V = 0, voltage_monitor_V = 0;
};

class AdcPort {
 public:
  virtual ~AdcPort() = default;
  virtual AdcVolts read() = 0;
};

class DacPort {
 public:
  virtual ~DacPort() = default;
  /// Sets the amplifier input; returns the volts actually produced (after quantisation).
  virtual double write(double dac_V) = 0;
};

struct AdcConfig {
  fs::path device;  ///< e.g. /sys/bus/iio/devices/iio:device0
  ChannelConfig laser{0, {}, {}}, current{1, {}, {}}, voltage{2, {}, {}};
};

struct DacConfig {
  fs::path device;
  ChannelConfig channel{0, {}, {}};
  int64_t min_raw = 0, max_raw = 65535;  ///< 16-bit unipolar by default
};

/// The files a device needs that do not exist (empty: all there). For a clear start-up error
/// (or to wait for an emulator to create them).
std::vector<fs::path> missing_files(const AdcConfig& c);
std::vector<fs::path> missing_files(const DacConfig& c);

class SysfsAdc final : public AdcPort {
 public:
  explicit SysfsAdc(const AdcConfig& c);
  AdcVolts read() override;
  const InputChannel& laser() const { return laser_; }
  const InputChannel& current() const { return current_; }
  const InputChannel& voltage() const { return voltage_; }

 private:
  InputChannel laser_, current_, voltage_;
};

class SysfsDac final : public DacPort {
 public:
  explicit SysfsDac(const DacConfig& c);
  double write(double dac_V) override;
  const OutputChannel& channel() const { return out_; }

 private:
  OutputChannel out_;
};

// ------------------------------------------------------------------------------------------
// The hardware side, for emulation on a fake tree (never on sysfs)

/// An emulated ADC: creates <dir>/name, the shared in_voltage_scale, per-channel
/// in_voltageN_offset and in_voltageN_raw (0); set_V() writes the code of a voltage
/// (atomically: temp file + rename).
class FakeAdc {
 public:
  FakeAdc(const fs::path& dir, const std::vector<int>& channels, double scale_mV,
          double offset = 0.0, std::string name = "hasel-fake-adc");
  /// raw = round(mV / scale - offset); returns the raw code written.
  int64_t set_V(int channel, double volts) const;
  void set_raw(int channel, int64_t raw) const;
  const fs::path& dir() const { return dir_; }

 private:
  fs::path dir_;
  double scale_mV_, offset_;
};

/// An emulated DAC: creates <dir>/name, out_voltageN_scale and out_voltageN_raw (0);
/// get_V() reads back what the amplifier service wrote.
class FakeDac {
 public:
  FakeDac(const fs::path& dir, int channel, double scale_mV, std::string name = "hasel-fake-dac");
  int64_t get_raw() const;
  double get_V() const { return static_cast<double>(get_raw()) * scale_mV_ * 1e-3; }
  const fs::path& dir() const { return dir_; }

 private:
  fs::path dir_;
  int channel_;
  double scale_mV_;
};

}  // namespace hasel::iio
