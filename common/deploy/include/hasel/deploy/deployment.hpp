// Deployment files (deploy/deployments/<name>.json, schema "hasel-deployment/1"; see
// deploy/README.md): which processes run, each with its program, config file, arguments,
// environment, domain id and partitions, and the network of the Cyclone XML. One file is the
// single source of both ways to start a deployment: `hasel launch` (processes on this machine)
// and `hasel compose` (a docker-compose file). Both go through make_plan(), so they run the same
// commands with the same configs and environment.
//
// Loading validates every key and throws DeploymentError "<file>: key '<key>': <problem>"
// ("<file>:<line>: invalid JSON: ..." for a syntax error).
#pragma once

#include <map>
#include <nlohmann/json.hpp>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "hasel/deploy/health.hpp"
#include "hasel/deploy/realtime.hpp"

namespace hasel::deploy {

class DeploymentError : public std::runtime_error {
 public:
  DeploymentError(const std::string& file, const std::string& key, const std::string& problem)
      : std::runtime_error(file + ": key '" + key + "': " + problem), file_(file), key_(key) {}
  explicit DeploymentError(const std::string& message) : std::runtime_error(message) {}
  const std::string& file() const { return file_; }
  const std::string& key() const { return key_; }

 private:
  std::string file_, key_;
};

/// What a process's exit means to the launcher.
enum class ExitRole {
  kEndsRun,       ///< "ends_run": its exit with status 0 ends the run normally (the lockstep plant)
  kFollowsRun,    ///< "follows_run" (default): exits by itself (status 0) when the run ends; if
                  ///< it leaves first, an ends_run exit must follow within end_grace_s
  kUntilStopped,  ///< "until_stopped": runs until the launcher stops it, last (the recorder)
};
const char* to_string(ExitRole r);

/// The Cyclone DDS network configuration of a deployment ("network").
struct NetworkSpec {
  std::string interface = "lo";                 ///< General/Interfaces/NetworkInterface name
  bool allow_multicast = false;                 ///< General/AllowMulticast
  std::vector<std::string> peers{"127.0.0.1"};  ///< Discovery/Peers (unicast discovery)
  int max_participant_index = 64;               ///< Discovery/MaxAutoParticipantIndex
  bool dont_route = true;                       ///< General/DontRoute (default: interface == lo)
};

/// One process of a deployment ("services[i]"). Strings keep their ${variables} unexpanded.
struct ServiceSpec {
  std::string name;     ///< unique; the log prefix and the compose service name
  std::string program;  ///< executable name: <bin-dir>/<program>/<program> or on PATH in the image
  std::string config;   ///< absolute path of the config file ("" = none)
  bool standard_args = true;
  std::vector<std::string> args;
  std::map<std::string, std::string> env;
  std::optional<int> domain_id;                        ///< default: the deployment's
  std::optional<std::vector<std::string>> partitions;  ///< default: [deployment partition]
  std::vector<std::string> after;                      ///< start once these are ready
  std::string ready_file;                              ///< ready once this file exists
  ExitRole exit = ExitRole::kFollowsRun;
  // Compose only (the launcher runs on the host, where these are given).
  std::vector<std::string>
      volumes;  ///< "host:container[:ro]", host absolute or relative to the source root
  std::vector<std::string> devices;
  bool privileged = false;
};

/// Services composed into one process ("containers[i]"): `hasel container` runs them as
/// components, one thread and participant each (services/container). Only the five loop
/// services can be components (composable_programs()); each service is in at most one.
struct ContainerSpec {
  std::string name;  ///< unique among services and containers; the process's log prefix
  std::string description;
  std::vector<std::string> services;  ///< names of "services" entries, in start order
};

/// The programs a container can run as components: the five loop services.
const std::vector<std::string>& composable_programs();

/// DDS Security of a deployment ("security"): "required" for the deployments that can reach
/// hardware (every process gets only its own identity's folder, HASEL_SECURITY_IDENTITY_DIR=
/// DIR/<program>, and runs under the identity of its kind; a plan without the material is an
/// error),
/// "optional" (default) for pure simulation (on when the material is given).
enum class SecurityMode { kOptional, kRequired };

struct Deployment {
  std::string file;  ///< the file it was loaded from
  std::string name;  ///< the file's stem
  std::string description;
  int domain_id = 0;
  std::string tag;        ///< Cyclone Discovery/Tag ("" = none)
  std::string partition;  ///< the device-layer partition ("sim", "rig", ...)
  NetworkSpec network;
  std::string run_dir;  ///< relative to the source root; default "results/<name>"
  double startup_timeout_s = 60;
  double end_grace_s = 20;
  double stop_grace_s = 5;
  std::map<std::string, std::string> env;
  HealthThresholds health;   ///< the run's health verdict (hasel/deploy/health.hpp)
  RealtimeOptions realtime;  ///< the services' real-time options (hasel/deploy/realtime.hpp)
  std::vector<ServiceSpec> services;
  std::vector<ContainerSpec> containers;  ///< none: every service a process of its own
  SecurityMode security = SecurityMode::kOptional;
};

/// Loads and validates a deployment file. Config paths are resolved against the file's folder
/// and must exist.
Deployment load_deployment(const std::string& path);

/// `name_or_path` if it names an existing file, else <root>/deploy/deployments/<name>.json.
/// Throws DeploymentError listing the deployments found when neither exists.
std::string find_deployment(const std::string& name_or_path, const std::string& root);

/// The names of <root>/deploy/deployments/*.json, sorted.
std::vector<std::string> list_deployments(const std::string& root);

/// Launch-time changes of a deployment (command-line options of `hasel launch`).
struct Overrides {
  std::optional<int> domain_id;  ///< every process
  std::optional<std::string> tag;
  std::optional<std::string> run_dir;  ///< absolute, or relative to the source root
  std::string only;                    ///< non-empty: just this service
  /// The `hasel security init` folder as the processes see it ("" = none). Required by a
  /// deployment with "security": "required".
  std::string security_dir;
  bool allow_missing_security = false;  ///< compose: the folder is given at `docker-compose up`
  bool processes = false;               ///< ignore "containers": every service a process of its own
};

/// One process, ready to start: program + args, with every variable expanded. Paths in args
/// are relative to the working directory (the source root) or absolute.
struct ProcessPlan {
  std::string name, program;
  std::vector<std::string> args;
  std::map<std::string, std::string> env;  ///< deployment env + service env (no CYCLONEDDS_URI)
  std::string config;                      ///< as passed after --config ("" = none)
  std::vector<std::string> after;
  std::string ready_file;
  ExitRole exit = ExitRole::kFollowsRun;
  std::vector<std::string> volumes, devices;
  bool privileged = false;
  /// A container ("containers"): program "hasel", args "container --services A,B --for A
  /// <A's args> --for B <B's args>"; the services it runs, and their programs (same order).
  std::vector<std::string> components, component_programs;
  std::vector<std::string> component_configs;  ///< each component's config, as `config`
};

struct Plan {
  std::string deployment, file, description;
  std::string root;     ///< absolute source root: the working directory of every process
  std::string run_dir;  ///< expanded; relative to root or absolute
  int domain_id = 0;
  std::string tag, partition;
  NetworkSpec network;
  std::string cyclone_xml;  ///< the generated Cyclone configuration (cyclone_xml())
  double startup_timeout_s = 60, end_grace_s = 20, stop_grace_s = 5;
  bool only = false;        ///< built with Overrides::only
  HealthThresholds health;  ///< the deployment's `health` section
  SecurityMode security = SecurityMode::kOptional;
  std::string security_dir;            ///< "" = DDS Security off
  std::vector<ProcessPlan> processes;  ///< in a start order that respects `after`
};

/// The processes of a deployment as both frontends run them. Variables in args, env values,
/// ready_file and volumes: ${run_dir} ${deployment} ${service} ${domain} ${tag} ${partition}; "$$"
/// is a literal "$". Standard args (unless "standard_args": false), before `args`:
///   --config <config> --domain <domain_id> [--tag <tag>] --partition <p>...
/// With a security_dir every process's environment has HASEL_SECURITY_IDENTITY_DIR=
/// <security_dir>/<program> (its own identity's folder, never the folder of every key).
/// Each of the deployment's "containers" (unless Overrides::processes or only) replaces its
/// services by one process at the place of its first service: program "hasel", args
/// `container --services A,B,.. --for A <A's args> --for B ...`, the union of their `after`
/// (outside the container) and env, exit ends_run if one of them is (else until_stopped if
/// one is, else follows_run). A container cannot run under DDS Security (Cyclone 0.10 sets
/// it per domain instance, one identity per process): a plan with a security_dir and a
/// container throws DeploymentError (run it with Overrides::processes).
/// Throws DeploymentError when a "required" deployment gets no security_dir (unless `allow_
/// missing_security`: compose, where the folder is given at `docker-compose up`), or a secured
/// one a domain id above 230.
Plan make_plan(const Deployment& d, const std::string& root, const Overrides& o = {});

/// Cyclone 0.10 XML for a deployment's network. For the default (lo, no multicast, peer
/// 127.0.0.1, index 64) it is exactly what the services build in code
/// (hasel::dds::loopback_config_xml with the same tag). One line, no comments.
std::string cyclone_xml(const NetworkSpec& n, const std::string& tag);

/// The plan as printed by `hasel launch --dry-run` (keys in deploy/README.md). `cyclone_uri`
/// is the CYCLONEDDS_URI value the launcher gives every process; `executables` maps process
/// names to the resolved executable paths (may be empty).
nlohmann::json plan_json(const Plan& p, const std::string& cyclone_uri,
                         const std::map<std::string, std::string>& executables = {});

}  // namespace hasel::deploy
