// Where an installed or built `hasel` finds its data (deploy/: services, scenarios,
// controllers, deployments, models) and its sibling service executables, relative to its own
// executable, never by a path fixed at build time: a copied tree runs its own files.
//
//   installed (cmake --install build --prefix P)   build tree (cmake -B build)
//   P/bin/hasel                                    build/tools/hasel/hasel
//   P/libexec/hasel-rig/<service>                  build/services/<service>/<service>
//   P/share/hasel-rig/deploy/...                   build/share/hasel-rig -> <source> (a link)
//
// $HASEL_DATA_DIR, when set and not empty, names the data folder (the one holding deploy/).
#pragma once

#include <string>

namespace hasel::deploy {

/// The name of the data folder under <prefix>/share and of the services' folder under
/// <prefix>/libexec.
inline constexpr const char* kInstallName = "hasel-rig";

/// The folder of the running executable (/proc/self/exe); "" if it cannot be read.
std::string self_dir();

/// The data folder: $HASEL_DATA_DIR if set and not empty; else the first of
/// <self>/../share/hasel-rig (installed) and <self>/../../share/hasel-rig (build tree) that
/// holds a deploy/ folder; else the installed location (so a missing file names where it was
/// looked for).
std::string data_dir();

/// data_dir()/deploy/<rel>.
std::string deploy_path(const std::string& rel);

/// The folder of the service executables: <self>/../libexec/hasel-rig when it exists
/// (installed), else <self>/../../services (build tree); "" if /proc/self/exe is unreadable.
std::string services_dir_beside_self();

}  // namespace hasel::deploy
