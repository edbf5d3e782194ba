// DDS failures as exceptions: every Cyclone return code < 0 becomes a hasel::dds::Error that
// names the C call that failed and carries Cyclone's own text (dds_strretcode), so a log line
// is enough to find the cause without a debugger.
#pragma once

#include <dds/dds.h>

#include <stdexcept>
#include <string>
#include <string_view>

namespace hasel::dds {

class Error : public std::runtime_error {
 public:
  // `call` is the failing function (e.g. "dds_create_participant"), `context` optional detail
  // such as a topic name; `code` is the Cyclone return code (DDS_RETCODE_*), or
  // DDS_RETCODE_ERROR for failures detected by this layer itself.
  Error(dds_return_t code, std::string call, std::string_view context = {});

  dds_return_t code() const noexcept { return code_; }
  const std::string& call() const noexcept { return call_; }
  // Cyclone's text for code(), e.g. "Bad Parameter".
  std::string cyclone_message() const;

 private:
  dds_return_t code_;
  std::string call_;
};

// Throws Error unless ret >= 0; returns ret so entity-creating calls can be wrapped inline:
//   dds_entity_t pp = check(dds_create_participant(...), "dds_create_participant");
dds_return_t check(dds_return_t ret, const char* call, std::string_view context = {});

}  // namespace hasel::dds
