// The device backend of the device-facing services (sensor_acquisition, amplifier_output,
// plant_simulator) and the `iio` section of a rig configuration. See services/README.md,
// "Device backends".
//
//   "<service>": {"device": "dds" | "iio", ...}
//   "iio": {
//     "root": "/sys/bus/iio/devices",           // env HASEL_IIO_ROOT wins (fake trees)
//     "adc": {"device": "iio:device0",           // relative to root, or absolute
//             "laser":   {"channel": 0},         // + optional "scale_mV", "offset" (else sysfs)
//             "current": {"channel": 1},
//             "voltage": {"channel": 2}},
//     "dac": {"device": "iio:device1", "channel": 0, "min_raw": 0, "max_raw": 65535}
//   }                                            // + optional "scale_mV", "offset"
#pragma once

#include <cstdlib>
#include <iostream>
#include <string>
#include <vector>

#include "hasel/iio/iio.hpp"
#include "hasel/service/runtime.hpp"

namespace hasel::service {

enum class DeviceBackend { kDds, kIio, kShadow };

inline const char* to_string(DeviceBackend d) {
  return d == DeviceBackend::kDds ? "dds" : d == DeviceBackend::kIio ? "iio" : "shadow";
}

/// `<section>.device`: "dds" (default) or "iio" (and "shadow" where allowed).
inline DeviceBackend device_backend(const Config& section, bool allow_shadow = false) {
  const std::string d = section.string("device", "dds");
  if (d == "dds") return DeviceBackend::kDds;
  if (d == "iio") return DeviceBackend::kIio;
  if (d == "shadow" && allow_shadow) return DeviceBackend::kShadow;
  section.fail("device", std::string("expected \"dds\" or \"iio\"") +
                             (allow_shadow ? " or \"shadow\"" : "") + ", got \"" + d + "\"");
}

struct IioSettings {
  std::string root;         ///< where relative device paths start
  std::string root_source;  ///< "HASEL_IIO_ROOT", "<file>: iio.root" or "default"
  iio::AdcConfig adc;
  iio::DacConfig dac;
};

inline constexpr const char* kIioRootEnv = "HASEL_IIO_ROOT";
inline constexpr const char* kSysfsIioRoot = "/sys/bus/iio/devices";

namespace detail {
inline iio::ChannelConfig parse_channel(const Config& s, int def_channel) {
  s.allow_only({"channel", "scale_mV", "offset"});
  iio::ChannelConfig c;
  c.channel = static_cast<int>(s.integer("channel", def_channel, 0, 1023));
  if (s.has("scale_mV")) c.scale_mV = s.number("scale_mV", std::nullopt, 1e-12, 1e12);
  if (s.has("offset")) c.offset = s.number("offset", std::nullopt, -1e12, 1e12);
  return c;
}
}  // namespace detail

/// Parses root.iio (file and key named on errors). Device paths are resolved but not opened.
inline IioSettings parse_iio(const Config& root) {
  const Config s = root.section("iio");
  s.allow_only({"root", "adc", "dac", "description"});
  IioSettings out;
  if (const char* env = std::getenv(kIioRootEnv); env && *env) {
    out.root = env;
    out.root_source = kIioRootEnv;
  } else if (s.has("root")) {
    out.root = s.path("root");
    out.root_source = root.file() + ": iio.root";
  } else {
    out.root = kSysfsIioRoot;
    out.root_source = "default";
  }
  const auto dev = [&](const Config& c, const char* def) {
    iio::fs::path p = c.string("device", def);
    if (p.empty()) c.fail("device", "must not be empty");
    return p.is_absolute() ? p : iio::fs::path(out.root) / p;
  };
  const Config a = s.section("adc");
  a.allow_only({"device", "laser", "current", "voltage"});
  out.adc.device = dev(a, "iio:device0");
  out.adc.laser = detail::parse_channel(a.section("laser"), 0);
  out.adc.current = detail::parse_channel(a.section("current"), 1);
  out.adc.voltage = detail::parse_channel(a.section("voltage"), 2);
  if (out.adc.laser.channel == out.adc.current.channel ||
      out.adc.laser.channel == out.adc.voltage.channel ||
      out.adc.current.channel == out.adc.voltage.channel) {
    a.fail("laser", "laser, current and voltage need three different channels");
  }
  const Config d = s.section("dac");
  d.allow_only({"device", "channel", "scale_mV", "offset", "min_raw", "max_raw"});
  out.dac.device = dev(d, "iio:device1");
  out.dac.channel.channel = static_cast<int>(d.integer("channel", 0, 0, 1023));
  if (d.has("scale_mV")) out.dac.channel.scale_mV = d.number("scale_mV", std::nullopt, 1e-12, 1e12);
  if (d.has("offset")) out.dac.channel.offset = d.number("offset", std::nullopt, -1e12, 1e12);
  out.dac.min_raw = d.integer("min_raw", 0, -(int64_t{1} << 40), int64_t{1} << 40);
  out.dac.max_raw = d.integer("max_raw", 65535, -(int64_t{1} << 40), int64_t{1} << 40);
  if (out.dac.min_raw >= out.dac.max_raw) d.fail("max_raw", "must be > min_raw");
  return out;
}

/// Waits up to timeout_s for a device's files (an emulator may still be creating them), then
/// throws iio::IioError naming every missing file. Returns false on a stop signal.
template <typename DeviceConfig>
bool wait_for_device(const DeviceConfig& c, const std::string& instance, double timeout_s,
                     const Signals& sig) {
  bool told = false;
  std::vector<iio::fs::path> missing;
  const bool ok = wait_until(
      [&] {
        missing = iio::missing_files(c);
        if (!missing.empty() && !told) {
          std::cerr << instance << ": waiting for " << missing.front().string() << "\n";
          told = true;
        }
        return missing.empty();
      },
      timeout_s, sig);
  if (ok) return true;
  if (sig.stop_requested()) return false;
  std::string m;
  for (const auto& f : missing) m += (m.empty() ? "" : ", ") + f.string();
  throw iio::IioError("IIO device " + c.device.string() + " not ready after " +
                      std::to_string(timeout_s) + " s: missing " + m);
}

}  // namespace hasel::service
