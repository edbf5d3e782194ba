// Bounded IDL strings are char arrays (char name[N + 1]); these helpers fill and read them
// without overflow and without silently cutting data that must not be cut.
#pragma once

#include <cstddef>
#include <cstring>
#include <stdexcept>
#include <string>
#include <string_view>

namespace hasel::dds {

// Copies `src` and NUL-terminates; throws std::length_error if it does not fit (use for
// identifiers and JSON, where a truncated value would be wrong rather than shorter).
template <std::size_t N>
void set_string(char (&dst)[N], std::string_view src) {
  static_assert(N > 0);
  if (src.size() > N - 1) {
    throw std::length_error("string of " + std::to_string(src.size()) +
                            " chars exceeds IDL bound " + std::to_string(N - 1));
  }
  std::memcpy(dst, src.data(), src.size());
  dst[src.size()] = '\0';
}

// Copies at most N-1 chars (use for human-readable reasons); returns false if it cut.
template <std::size_t N>
bool set_string_truncated(char (&dst)[N], std::string_view src) noexcept {
  static_assert(N > 0);
  const std::size_t n = src.size() < N - 1 ? src.size() : N - 1;
  std::memcpy(dst, src.data(), n);
  dst[n] = '\0';
  return n == src.size();
}

template <std::size_t N>
std::string_view get_string(const char (&src)[N]) noexcept {
  return std::string_view(src, strnlen(src, N));
}

}  // namespace hasel::dds
