#include "hasel/dds/error.hpp"

namespace hasel::dds {
namespace {

std::string compose(dds_return_t code, const std::string& call, std::string_view context) {
  std::string msg = call + " failed: " + dds_strretcode(code) + " (" + std::to_string(code) + ")";
  if (!context.empty()) {
    msg += ": ";
    msg += context;
  }
  return msg;
}

}  // namespace

Error::Error(dds_return_t code, std::string call, std::string_view context)
    : std::runtime_error(compose(code, call, context)), code_(code), call_(std::move(call)) {}

std::string Error::cyclone_message() const { return dds_strretcode(code_); }

dds_return_t check(dds_return_t ret, const char* call, std::string_view context) {
  if (ret < 0) throw Error(ret, call, context);
  return ret;
}

}  // namespace hasel::dds
