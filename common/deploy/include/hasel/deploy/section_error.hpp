// The error of a bad section of a deployment or service configuration ("health", "realtime"):
// the message "key '<section>.<key>': <what>", the key and the problem apart for callers that
// prefix the file.
#pragma once

#include <stdexcept>
#include <string>
#include <utility>

namespace hasel::deploy {

class SectionConfigError : public std::runtime_error {
 public:
  SectionConfigError(const std::string& section, std::string key, const std::string& what)
      : std::runtime_error("key '" + section + (key.empty() ? "" : "." + key) + "': " + what),
        key_(std::move(key)),
        what_(what) {}
  const std::string& key() const { return key_; }
  const std::string& problem() const { return what_; }

 private:
  std::string key_, what_;
};

}  // namespace hasel::deploy
