// Configuration files of the services: a view of one JSON object whose errors name the file and
// the full dotted key.
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

namespace hasel::service {

/// "<file>: <key>: <problem>". Every service prints it and exits with status 2.
class ConfigError : public std::runtime_error {
 public:
  ConfigError(const std::string& file, const std::string& key, const std::string& problem)
      : std::runtime_error(file + ": " + key + ": " + problem), file_(file), key_(key) {}
  const std::string& file() const { return file_; }
  const std::string& key() const { return key_; }

 private:
  std::string file_, key_;
};

/// A view of one JSON object of a config file. Keys are plain member names; errors name the
/// full dotted key ("amplifier_output.watchdog_periods").
class Config {
 public:
  /// Reads and parses a file; throws ConfigError(file, "(file)", ...) on I/O or JSON errors.
  static Config load(const std::string& path);
  Config(nlohmann::json j, std::string file, std::string prefix, std::string base_dir);

  bool has(const std::string& key) const;
  /// A sub-object (an empty one when absent). Throws if present but not an object.
  Config section(const std::string& key) const;
  double number(const std::string& key, std::optional<double> def = std::nullopt,
                double min = -1e300, double max = 1e300) const;
  int64_t integer(const std::string& key, std::optional<int64_t> def = std::nullopt,
                  int64_t min = INT64_MIN, int64_t max = INT64_MAX) const;
  bool boolean(const std::string& key, std::optional<bool> def = std::nullopt) const;
  std::string string(const std::string& key, std::optional<std::string> def = std::nullopt) const;
  /// A file name, resolved relative to the config file's folder (absolute paths unchanged).
  std::string path(const std::string& key, std::optional<std::string> def = std::nullopt) const;
  std::vector<std::string> strings(
      const std::string& key, std::optional<std::vector<std::string>> def = std::nullopt) const;
  /// Throws on a key not in `allowed` (catches typos such as "watchdog_period").
  void allow_only(const std::vector<std::string>& allowed) const;

  const nlohmann::json& raw() const { return j_; }
  const std::string& file() const { return file_; }
  std::string key_name(const std::string& key) const {
    return prefix_.empty() ? key : prefix_ + "." + key;
  }
  [[noreturn]] void fail(const std::string& key, const std::string& problem) const {
    throw ConfigError(file_, key_name(key), problem);
  }

 private:
  const nlohmann::json* find(const std::string& key) const;
  nlohmann::json j_;
  std::string file_, prefix_, base_dir_;
};

}  // namespace hasel::service
