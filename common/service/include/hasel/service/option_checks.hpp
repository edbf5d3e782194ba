// CLI11 checks for the numeric options of `hasel`: CLI11's own PositiveNumber / NonNegativeNumber
// / Range let nan and inf through (every comparison with nan is false), so each of these first
// requires a finite number. CLI11 names the option in its error ("--mass-scale: ...").
#pragma once

#include <CLI/CLI.hpp>
#include <cmath>
#include <sstream>
#include <string>
#include <vector>

namespace hasel::cli::checks {

/// The items of repeatable list options given as "a,b" or "a --x b": each value split at
/// commas, empty items dropped.
inline std::vector<std::string> split_commas(const std::vector<std::string>& values) {
  std::vector<std::string> out;
  for (const auto& s : values) {
    std::stringstream ss(s);
    std::string part;
    while (std::getline(ss, part, ','))
      if (!part.empty()) out.push_back(part);
  }
  return out;
}

namespace detail {
inline std::string parse_finite(const std::string& s, double& x) {
  if (!CLI::detail::lexical_cast(s, x)) return "not a number: " + s;
  if (!std::isfinite(x)) return "not a finite number: " + s;
  return {};
}
}  // namespace detail

// Any finite number.
inline const CLI::Validator kFinite(
    [](std::string& s) {
      double x = 0;
      return detail::parse_finite(s, x);
    },
    "FINITE");

// A finite number > 0.
inline const CLI::Validator kPositive(
    [](std::string& s) {
      double x = 0;
      if (auto e = detail::parse_finite(s, x); !e.empty()) return e;
      return x > 0 ? std::string() : "must be > 0, got " + s;
    },
    "POSITIVE");

// A finite number >= 0.
inline const CLI::Validator kNonNegative(
    [](std::string& s) {
      double x = 0;
      if (auto e = detail::parse_finite(s, x); !e.empty()) return e;
      return x >= 0 ? std::string() : "must be >= 0, got " + s;
    },
    "NONNEGATIVE");

// diagnose --fit-rate: -1 (the loaded rate), 0 (chosen per record) or a rate > 0.
inline const CLI::Validator kFitRate(
    [](std::string& s) {
      double x = 0;
      if (auto e = detail::parse_finite(s, x); !e.empty()) return e;
      return x == -1 || x >= 0 ? std::string() : "must be -1, 0 or a rate > 0, got " + s;
    },
    "RATE|0|-1");

// A finite number in [lo, hi].
inline CLI::Validator range(double lo, double hi) {
  return CLI::Validator(
      [lo, hi](std::string& s) {
        double x = 0;
        if (auto e = detail::parse_finite(s, x); !e.empty()) return e;
        if (x < lo || x > hi) {
          return "must be in [" + CLI::detail::to_string(lo) + ", " + CLI::detail::to_string(hi) +
                 "], got " + s;
        }
        return std::string();
      },
      "[" + CLI::detail::to_string(lo) + " - " + CLI::detail::to_string(hi) + "]");
}

}  // namespace hasel::cli::checks
