#pragma once
#include <string>

#include "hasel/control/config_files.hpp"

namespace hasel::control::test {

inline std::string deploy(const std::string& rel) {
  return std::string(HASEL_SOURCE_DIR) + "/deploy/" + rel;
}

inline ClosedLoopConfig scenario_with(const std::string& scenario, const std::string& controller) {
  const auto sf = load_scenario_file(deploy("scenarios/" + scenario));
  return with_controller(sf.config, load_controller_file(deploy("controllers/" + controller)));
}

}  // namespace hasel::control::test
