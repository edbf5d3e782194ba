// DDS Security configuration beyond LoopbackOptions::security: the Cyclone XML fragment for
// another configuration (CYCLONEDDS_URI), and how a process finds its material.
#pragma once

#include <optional>
#include <string>

#include "hasel/dds/domain_participant.hpp"

namespace hasel::dds {

// The environment variable naming a `hasel security init` folder: set, every service uses the
// identity of its kind from there (`hasel launch --security` and compose set it per process).
inline constexpr const char* kSecurityDirEnv = "HASEL_SECURITY_DIR";

// The Cyclone XML fragment "<CycloneDDS><Domain Id="any"><Security>...</Security>..." that
// turns DDS Security on with `files`, to append (comma-separated) to another configuration
// such as CYCLONEDDS_URI. Throws Error (BAD_PARAMETER) on a path Cyclone's XML cannot carry.
std::string security_config_xml(const SecurityFiles& files);

// security_files($HASEL_SECURITY_DIR, identity), or nullopt when the variable is unset or
// empty. Throws as security_files() (missing file, private key readable by group or others).
std::optional<SecurityFiles> security_from_env(const std::string& identity);

}  // namespace hasel::dds
