#include "hasel/service/config.hpp"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <utility>

namespace hasel::service {

namespace fs = std::filesystem;
using nlohmann::json;

Config Config::load(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw ConfigError(path, "(file)", "cannot open");
  json j;
  try {
    in >> j;
  } catch (const std::exception& e) {
    throw ConfigError(path, "(file)", std::string("invalid JSON: ") + e.what());
  }
  if (!j.is_object()) throw ConfigError(path, "(file)", "top level must be an object");
  return Config(std::move(j), path, "", fs::absolute(path).parent_path().string());
}

Config::Config(json j, std::string file, std::string prefix, std::string base_dir)
    : j_(std::move(j)),
      file_(std::move(file)),
      prefix_(std::move(prefix)),
      base_dir_(std::move(base_dir)) {}

const json* Config::find(const std::string& key) const {
  if (!j_.is_object()) return nullptr;
  auto it = j_.find(key);
  return it == j_.end() ? nullptr : &*it;
}

bool Config::has(const std::string& key) const { return find(key) != nullptr; }

Config Config::section(const std::string& key) const {
  const json* v = find(key);
  if (v && !v->is_object()) fail(key, "expected an object");
  return Config(v ? *v : json::object(), file_, key_name(key), base_dir_);
}

double Config::number(const std::string& key, std::optional<double> def, double min,
                      double max) const {
  const json* v = find(key);
  if (!v) {
    if (!def) fail(key, "missing (a number is required)");
    return *def;
  }
  if (!v->is_number()) fail(key, "expected a number, got " + v->dump());
  const double x = v->get<double>();
  if (!std::isfinite(x) || x < min || x > max) {
    fail(key,
         "value " + v->dump() + " outside [" + json(min).dump() + ", " + json(max).dump() + "]");
  }
  return x;
}

int64_t Config::integer(const std::string& key, std::optional<int64_t> def, int64_t min,
                        int64_t max) const {
  const json* v = find(key);
  if (!v) {
    if (!def) fail(key, "missing (an integer is required)");
    return *def;
  }
  if (!v->is_number_integer()) fail(key, "expected an integer, got " + v->dump());
  const int64_t x = v->get<int64_t>();
  if (x < min || x > max) {
    fail(key, "value " + v->dump() + " outside [" + std::to_string(min) + ", " +
                  std::to_string(max) + "]");
  }
  return x;
}

bool Config::boolean(const std::string& key, std::optional<bool> def) const {
  const json* v = find(key);
  if (!v) {
    if (!def) fail(key, "missing (true/false is required)");
    return *def;
  }
  if (!v->is_boolean()) fail(key, "expected true or false, got " + v->dump());
  return v->get<bool>();
}

std::string Config::string(const std::string& key, std::optional<std::string> def) const {
  const json* v = find(key);
  if (!v) {
    if (!def) fail(key, "missing (a string is required)");
    return *def;
  }
  if (!v->is_string()) fail(key, "expected a string, got " + v->dump());
  return v->get<std::string>();
}

std::string Config::path(const std::string& key, std::optional<std::string> def) const {
  std::string p = string(key, def);
  if (p.empty()) return p;
  fs::path fp(p);
  if (fp.is_relative()) fp = fs::path(base_dir_) / fp;
  return fp.lexically_normal().string();
}

std::vector<std::string> Config::strings(const std::string& key,
                                         std::optional<std::vector<std::string>> def) const {
  const json* v = find(key);
  if (!v) {
    if (!def) fail(key, "missing (an array of strings is required)");
    return *def;
  }
  if (!v->is_array()) fail(key, "expected an array of strings");
  std::vector<std::string> out;
  for (const auto& e : *v) {
    if (!e.is_string()) fail(key, "expected an array of strings, got " + e.dump());
    out.push_back(e.get<std::string>());
  }
  return out;
}

void Config::allow_only(const std::vector<std::string>& allowed) const {
  if (!j_.is_object()) return;
  for (auto it = j_.begin(); it != j_.end(); ++it) {
    if (std::find(allowed.begin(), allowed.end(), it.key()) == allowed.end()) {
      fail(it.key(), "unknown key");
    }
  }
}

}  // namespace hasel::service
