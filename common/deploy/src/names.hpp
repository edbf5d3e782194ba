// Name checks shared by the deployment loader (deployment.cpp) and the plan (plan.cpp).
#pragma once

#include <algorithm>
#include <string>

namespace hasel::deploy::names {

// Cyclone tags/partitions, compose names: [A-Za-z0-9_.-]+.
inline bool is_token(const std::string& s) {
  if (s.empty()) return false;
  return std::all_of(s.begin(), s.end(), [](char c) {
    return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_' ||
           c == '.' || c == '-';
  });
}

// No markup, no Cyclone $VAR expansion: safe inside the generated Cyclone XML.
inline bool is_xml_safe(const std::string& s) {
  return !s.empty() && s.find_first_of("<>&\"'$ \t\n") == std::string::npos;
}

}  // namespace hasel::deploy::names
