// docker-compose file of a deployment plan (see deploy/README.md, "Compose"). One compose
// service per process, host networking (Cyclone DDS discovery and the loopback interface work as
// on the host), the image built from deploy/docker/Dockerfile with the source tree at
// /opt/hasel-rig (the working directory, so the relative paths of the plan hold), every service
// with the plan's command and environment plus CYCLONEDDS_URI pointing at the generated Cyclone
// XML, mounted from beside the compose file.
//
// The YAML is a small subset so that it can be read back without a YAML library: block
// mappings with plain keys, and every leaf value in JSON syntax on one line (double-quoted
// strings, numbers, booleans, [arrays], {objects}), "$" written "$$" (compose interpolation).
#pragma once

#include <string>

#include "hasel/deploy/deployment.hpp"

namespace hasel::deploy {

struct ComposeOptions {
  std::string compose_dir;  ///< absolute folder the file is written to (relative paths from it)
  std::string image = "hasel-rig:latest";
  std::string image_root = "/opt/hasel-rig";            ///< source tree in the image (working_dir)
  std::string dockerfile = "deploy/docker/Dockerfile";  ///< relative to the source root
  std::string cyclone_file = "cyclonedds.xml";          ///< beside the compose file
  std::string cyclone_mount = "/etc/cyclonedds/cyclonedds.xml";
  /// Where a secured plan's `hasel security init` folder is in the containers: each container
  /// mounts (read-only) only its program's identity folder ${HASEL_SECURITY_DIR}/<program>
  /// (host folder default /etc/hasel-rig/security, given at `docker-compose up`) at
  /// <this>/<program>, its HASEL_SECURITY_IDENTITY_DIR; make the plan with
  /// Overrides::security_dir = this.
  std::string security_mount = "/run/hasel-security";
};

/// The compose file's text. Throws DeploymentError when a file the services need lies outside
/// the source root (the image only holds the source tree).
std::string render_compose(const Plan& plan, const ComposeOptions& options);

/// The Cyclone XML file written beside the compose file (plan.cyclone_xml + a comment line).
std::string render_cyclone_file(const Plan& plan);

/// The folder of a deployment's committed generated files: <root>/deploy/compose/<name>.
std::string compose_dir_of(const std::string& root, const std::string& deployment);

}  // namespace hasel::deploy
