// Loading and checking a deployment file (deploy/deployments/*.json, deploy/README.md):
// load_deployment, list_deployments, find_deployment. The launch plan made from it is in
// plan.cpp.
#include "hasel/deploy/deployment.hpp"

#include <algorithm>
#include <filesystem>
#include <fstream>
#include <functional>
#include <set>
#include <sstream>

#include "names.hpp"

namespace hasel::deploy {
namespace {

namespace fs = std::filesystem;
using names::is_token;
using names::is_xml_safe;
using nlohmann::json;

constexpr const char* kSchema = "hasel-deployment/1";

bool is_service_name(const std::string& s) {
  return is_token(s) && ((s[0] >= 'a' && s[0] <= 'z') || (s[0] >= '0' && s[0] <= '9')) &&
         std::none_of(s.begin(), s.end(), [](char c) { return c >= 'A' && c <= 'Z'; });
}

bool is_env_name(const std::string& s) {
  if (s.empty() || (s[0] >= '0' && s[0] <= '9')) return false;
  return std::all_of(s.begin(), s.end(), [](char c) {
    return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z') || (c >= '0' && c <= '9') || c == '_';
  });
}

/// A JSON object of the file with its dotted key prefix, for messages naming file and key.
class Obj {
 public:
  Obj(const json& j, std::string file, std::string prefix)
      : j_(j), file_(std::move(file)), prefix_(std::move(prefix)) {}

  std::string key(const std::string& k) const { return prefix_.empty() ? k : prefix_ + "." + k; }
  [[noreturn]] void fail(const std::string& k, const std::string& what) const {
    throw DeploymentError(file_, key(k), what);
  }
  bool has(const std::string& k) const { return j_.contains(k); }
  const json& at(const std::string& k) const { return j_.at(k); }
  const std::string& file() const { return file_; }

  void allow_only(const std::set<std::string>& allowed) const {
    for (const auto& [k, v] : j_.items()) {
      if (!allowed.count(k)) {
        std::string list;
        for (const auto& a : allowed) list += (list.empty() ? "" : ", ") + a;
        fail(k, "unknown key (allowed: " + list + ")");
      }
    }
  }
  std::string str(const std::string& k, std::optional<std::string> def = std::nullopt) const {
    if (!has(k)) {
      if (def) return *def;
      fail(k, "missing (a string)");
    }
    if (!j_[k].is_string()) fail(k, "expected a string, got " + dump(j_[k]));
    return j_[k].get<std::string>();
  }
  bool boolean(const std::string& k, bool def) const {
    if (!has(k)) return def;
    if (!j_[k].is_boolean()) fail(k, "expected true or false, got " + dump(j_[k]));
    return j_[k].get<bool>();
  }
  double number(const std::string& k, double def, double lo, double hi) const {
    if (!has(k)) return def;
    if (!j_[k].is_number()) fail(k, "expected a number, got " + dump(j_[k]));
    const double v = j_[k].get<double>();
    if (!(v >= lo && v <= hi))
      fail(k, "value " + dump(j_[k]) + " outside [" + num(lo) + ", " + num(hi) + "]");
    return v;
  }
  int integer(const std::string& k, std::optional<int> def, int lo, int hi) const {
    if (!has(k)) {
      if (def) return *def;
      fail(k, "missing (an integer in [" + std::to_string(lo) + ", " + std::to_string(hi) + "])");
    }
    if (!j_[k].is_number_integer()) fail(k, "expected an integer, got " + dump(j_[k]));
    const auto v = j_[k].get<int64_t>();
    if (v < lo || v > hi)
      fail(k, "value " + std::to_string(v) + " outside [" + std::to_string(lo) + ", " +
                  std::to_string(hi) + "]");
    return static_cast<int>(v);
  }
  std::vector<std::string> strings(const std::string& k) const {
    if (!has(k)) return {};
    if (!j_[k].is_array()) fail(k, "expected an array of strings, got " + dump(j_[k]));
    std::vector<std::string> out;
    for (std::size_t i = 0; i < j_[k].size(); ++i) {
      if (!j_[k][i].is_string())
        fail(k + "[" + std::to_string(i) + "]", "expected a string, got " + dump(j_[k][i]));
      out.push_back(j_[k][i].get<std::string>());
    }
    return out;
  }
  std::map<std::string, std::string> string_map(const std::string& k) const {
    if (!has(k)) return {};
    if (!j_[k].is_object()) fail(k, "expected an object of strings, got " + dump(j_[k]));
    std::map<std::string, std::string> out;
    for (const auto& [name, v] : j_[k].items()) {
      if (!v.is_string()) fail(k + "." + name, "expected a string, got " + dump(v));
      out[name] = v.get<std::string>();
    }
    return out;
  }
  Obj section(const std::string& k) const {
    static const json kEmpty = json::object();
    if (!has(k)) return Obj(kEmpty, file_, key(k));
    if (!j_[k].is_object()) fail(k, "expected an object, got " + dump(j_[k]));
    return Obj(j_[k], file_, key(k));
  }

 private:
  static std::string dump(const json& v) {
    std::string s = v.dump();
    return s.size() > 60 ? s.substr(0, 57) + "..." : s;
  }
  static std::string num(double v) {
    std::ostringstream o;
    o << v;
    return o.str();
  }
  const json& j_;
  std::string file_, prefix_;
};

ExitRole parse_exit(const Obj& o, const std::string& k) {
  const std::string s = o.str(k, "follows_run");
  if (s == "ends_run") return ExitRole::kEndsRun;
  if (s == "follows_run") return ExitRole::kFollowsRun;
  if (s == "until_stopped") return ExitRole::kUntilStopped;
  o.fail(k, "expected \"ends_run\", \"follows_run\" or \"until_stopped\", got \"" + s + "\"");
}

/// Checks the ${...} of a string against the known variable names.
void check_vars(const Obj& o, const std::string& k, const std::string& s) {
  static const std::set<std::string> kVars = {"run_dir", "deployment", "service",
                                              "domain",  "tag",        "partition"};
  for (std::size_t p = 0; (p = s.find('$', p)) != std::string::npos;) {
    if (p + 1 < s.size() && s[p + 1] == '$') {
      p += 2;
      continue;
    }
    const auto e = s.find('}', p);
    if (p + 1 >= s.size() || s[p + 1] != '{' || e == std::string::npos)
      o.fail(k, "'$' starts neither ${variable} nor $$ in \"" + s + "\"");
    const std::string v = s.substr(p + 2, e - p - 2);
    if (!kVars.count(v))
      o.fail(k, "unknown variable ${" + v +
                    "} (known: run_dir, deployment, service, domain, tag, partition)");
    p = e + 1;
  }
}

std::vector<std::string> partitions_of(const Obj& o, const std::string& k) {
  const auto ps = o.strings(k);
  if (ps.empty()) o.fail(k, "needs at least one partition");
  for (std::size_t i = 0; i < ps.size(); ++i) {
    if (!is_token(ps[i]))
      o.fail(k + "[" + std::to_string(i) + "]",
             "partition \"" + ps[i] + "\" may only use [A-Za-z0-9_.-]");
  }
  return ps;
}

ServiceSpec parse_service(const Obj& s, const fs::path& dir) {
  s.allow_only({"name", "description", "program", "config", "standard_args", "args", "env",
                "domain_id", "partitions", "after", "ready_file", "exit", "volumes", "devices",
                "privileged"});
  ServiceSpec v;
  v.name = s.str("name");
  if (!is_service_name(v.name))
    s.fail("name", "\"" + v.name + "\" is not a service name ([a-z0-9][a-z0-9_.-]*)");
  v.program = s.str("program", v.name);
  if (!is_token(v.program) || v.program == "." || v.program == "..")
    s.fail("program", "\"" + v.program + "\" is not an executable name ([A-Za-z0-9_.-], no '/')");
  if (s.has("config")) {
    const std::string c = s.str("config");
    if (c.empty()) s.fail("config", "must not be empty (leave the key out for none)");
    const fs::path p = fs::path(c).is_absolute() ? fs::path(c) : dir / c;
    std::error_code ec;
    if (!fs::is_regular_file(p, ec))
      s.fail("config", "file " + p.lexically_normal().string() + " not found");
    v.config = fs::absolute(p).lexically_normal().string();
  }
  v.standard_args = s.boolean("standard_args", true);
  v.args = s.strings("args");
  for (std::size_t i = 0; i < v.args.size(); ++i)
    check_vars(s, "args[" + std::to_string(i) + "]", v.args[i]);
  v.env = s.string_map("env");
  for (const auto& [k, val] : v.env) {
    if (!is_env_name(k)) s.fail("env." + k, "not an environment variable name");
    if (k == "CYCLONEDDS_URI")
      s.fail("env." + k, "set by the launcher and compose from \"network\"");
    check_vars(s, "env." + k, val);
  }
  if (s.has("domain_id")) v.domain_id = s.integer("domain_id", std::nullopt, 0, 232);
  if (s.has("partitions")) v.partitions = partitions_of(s, "partitions");
  v.after = s.strings("after");
  v.ready_file = s.str("ready_file", "");
  check_vars(s, "ready_file", v.ready_file);
  v.exit = parse_exit(s, "exit");
  v.volumes = s.strings("volumes");
  for (std::size_t i = 0; i < v.volumes.size(); ++i) {
    if (v.volumes[i].find(':') == std::string::npos)
      s.fail("volumes[" + std::to_string(i) + "]", "expected \"host:container[:mode]\"");
    check_vars(s, "volumes[" + std::to_string(i) + "]", v.volumes[i]);
  }
  v.devices = s.strings("devices");
  v.privileged = s.boolean("privileged", false);
  return v;
}

/// "containers": [{"name", "description", "services": [...]}], against the parsed services.
std::vector<ContainerSpec> parse_containers(const Obj& r,
                                            const std::vector<ServiceSpec>& services) {
  std::vector<ContainerSpec> out;
  if (!r.has("containers")) return out;
  if (!r.at("containers").is_array())
    r.fail("containers", "expected an array of container objects");
  const auto& composable = composable_programs();
  std::set<std::string> names, placed;
  for (const auto& s : services) names.insert(s.name);
  for (std::size_t i = 0; i < r.at("containers").size(); ++i) {
    const std::string key = "containers[" + std::to_string(i) + "]";
    const json& cj = r.at("containers")[i];
    if (!cj.is_object()) r.fail(key, "expected an object");
    const Obj c(cj, r.file(), key);
    c.allow_only({"name", "description", "services"});
    ContainerSpec spec;
    spec.name = c.str("name");
    if (!is_service_name(spec.name))
      c.fail("name", "\"" + spec.name + "\" must use [a-z0-9_.-] and start with a letter or digit");
    if (!names.insert(spec.name).second)
      c.fail("name", "\"" + spec.name + "\" is already the name of a service or container");
    spec.description = c.str("description", "");
    spec.services = c.strings("services");
    if (spec.services.empty()) c.fail("services", "expected a non-empty array of service names");
    std::map<std::string, std::string> env;
    for (std::size_t k = 0; k < spec.services.size(); ++k) {
      const std::string& m = spec.services[k];
      const std::string mk = "services[" + std::to_string(k) + "]";
      const auto it = std::find_if(services.begin(), services.end(),
                                   [&](const ServiceSpec& x) { return x.name == m; });
      if (it == services.end()) c.fail(mk, "no service named \"" + m + "\"");
      if (std::find(composable.begin(), composable.end(), it->program) == composable.end()) {
        std::string list;
        for (const auto& p : composable) list += (list.empty() ? "" : ", ") + p;
        c.fail(mk, "service \"" + m + "\" runs program " + it->program +
                       ", which cannot be a component (components: " + list + ")");
      }
      if (!placed.insert(m).second) c.fail(mk, "service \"" + m + "\" is already in a container");
      if (!it->ready_file.empty())
        c.fail(mk, "service \"" + m + "\" has a ready_file; a component cannot have one");
      for (const auto& [ek, ev] : it->env) {
        const auto e = env.emplace(ek, ev);
        if (!e.second && e.first->second != ev)
          c.fail(mk, "service \"" + m + "\" sets env." + ek +
                         " otherwise than another service of the container (one process, one "
                         "environment)");
      }
    }
    out.push_back(std::move(spec));
  }
  return out;
}

std::string read_file(const std::string& path) {
  std::ifstream in(path);
  if (!in) throw DeploymentError(path + ": cannot read the deployment file");
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

}  // namespace

const char* to_string(ExitRole r) {
  switch (r) {
    case ExitRole::kEndsRun:
      return "ends_run";
    case ExitRole::kFollowsRun:
      return "follows_run";
    case ExitRole::kUntilStopped:
      return "until_stopped";
  }
  return "?";
}

const std::vector<std::string>& composable_programs() {
  static const std::vector<std::string> kPrograms = {"reference_generator", "sensor_acquisition",
                                                     "controller", "amplifier_output",
                                                     "plant_simulator"};
  return kPrograms;
}

Deployment load_deployment(const std::string& path) {
  const std::string text = read_file(path);
  json j;
  try {
    j = json::parse(text);
  } catch (const json::parse_error& ex) {
    std::size_t line = 1;
    for (std::size_t k = 0; k < text.size() && k < ex.byte; ++k) line += text[k] == '\n';
    throw DeploymentError(path + ":" + std::to_string(line) + ": invalid JSON: " + ex.what());
  }
  if (!j.is_object()) throw DeploymentError(path, "(file)", "expected a JSON object");
  const Obj r(j, path, "");
  r.allow_only({"schema", "description", "domain_id", "tag", "partition", "network", "run_dir",
                "startup_timeout_s", "end_grace_s", "stop_grace_s", "env", "health", "services",
                "containers", "security", "realtime"});
  if (r.str("schema") != kSchema)
    r.fail("schema", "expected \"" + std::string(kSchema) + "\", got \"" + r.str("schema") + "\"");

  Deployment d;
  d.file = path;
  d.name = fs::path(path).stem().string();
  d.description = r.str("description", "");
  d.domain_id = r.integer("domain_id", std::nullopt, 0, 232);
  d.tag = r.str("tag", "");
  if (!d.tag.empty() && !is_token(d.tag))
    r.fail("tag", "\"" + d.tag + "\" may only use [A-Za-z0-9_.-]");
  const std::string sec = r.str("security", "optional");
  if (sec != "optional" && sec != "required")
    r.fail("security", "expected \"required\" or \"optional\", got \"" + sec + "\"");
  d.security = sec == "required" ? SecurityMode::kRequired : SecurityMode::kOptional;
  if (d.security == SecurityMode::kRequired && d.domain_id > 230)
    r.fail("domain_id",
           "a secured deployment needs a domain id in 0..230 (Cyclone 0.10's access control)");
  d.partition = r.str("partition");
  if (!is_token(d.partition))
    r.fail("partition", "\"" + d.partition + "\" may only use [A-Za-z0-9_.-]");

  const Obj n = r.section("network");
  n.allow_only({"interface", "allow_multicast", "peers", "max_participant_index", "dont_route"});
  d.network.interface = n.str("interface", "lo");
  if (!is_xml_safe(d.network.interface))
    n.fail("interface", "\"" + d.network.interface + "\" is not an interface name");
  d.network.allow_multicast = n.boolean("allow_multicast", false);
  if (n.has("peers")) d.network.peers = n.strings("peers");
  for (std::size_t i = 0; i < d.network.peers.size(); ++i) {
    if (!is_xml_safe(d.network.peers[i]))
      n.fail("peers[" + std::to_string(i) + "]",
             "\"" + d.network.peers[i] + "\" is not an address");
  }
  if (!d.network.allow_multicast && d.network.peers.empty())
    n.fail("peers", "without multicast, discovery needs at least one unicast peer");
  d.network.max_participant_index = n.integer("max_participant_index", 64, 0, 119);
  d.network.dont_route = n.boolean("dont_route", d.network.interface == "lo");

  d.run_dir = r.str("run_dir", "results/" + d.name);
  if (d.run_dir.empty()) r.fail("run_dir", "must not be empty");
  check_vars(r, "run_dir", d.run_dir);
  if (d.run_dir.find("${run_dir}") != std::string::npos) r.fail("run_dir", "cannot use ${run_dir}");
  d.startup_timeout_s = r.number("startup_timeout_s", 60, 0.1, 3600);
  d.end_grace_s = r.number("end_grace_s", 20, 0, 3600);
  d.stop_grace_s = r.number("stop_grace_s", 5, 0, 600);
  if (j.contains("realtime")) {
    try {
      d.realtime = parse_realtime(j["realtime"]);
    } catch (const RealtimeConfigError& e) {
      throw DeploymentError(path, "realtime" + (e.key().empty() ? "" : "." + e.key()), e.problem());
    }
  }
  try {
    d.health = health_of(j);
  } catch (const HealthConfigError& e) {
    throw DeploymentError(path, "health" + (e.key().empty() ? "" : "." + e.key()), e.problem());
  }
  d.env = r.string_map("env");
  for (const auto& [k, v] : d.env) {
    if (!is_env_name(k)) r.fail("env." + k, "not an environment variable name");
    if (k == "CYCLONEDDS_URI")
      r.fail("env." + k, "set by the launcher and compose from \"network\"");
    check_vars(r, "env." + k, v);
  }

  if (!r.has("services")) r.fail("services", "missing (an array of service objects)");
  if (!r.at("services").is_array() || r.at("services").empty())
    r.fail("services", "expected a non-empty array of service objects");
  const fs::path dir = fs::absolute(path).parent_path();
  std::set<std::string> names;
  for (std::size_t i = 0; i < r.at("services").size(); ++i) {
    const std::string key = "services[" + std::to_string(i) + "]";
    const json& sj = r.at("services")[i];
    if (!sj.is_object()) r.fail(key, "expected an object");
    ServiceSpec s = parse_service(Obj(sj, path, key), dir);
    if (!names.insert(s.name).second)
      Obj(sj, path, key).fail("name", "duplicate service \"" + s.name + "\"");
    d.services.push_back(std::move(s));
  }
  // `after` names existing services; no cycles.
  for (std::size_t i = 0; i < d.services.size(); ++i) {
    const Obj o(r.at("services")[i], path, "services[" + std::to_string(i) + "]");
    for (const auto& a : d.services[i].after) {
      if (!names.count(a)) o.fail("after", "no service named \"" + a + "\"");
      if (a == d.services[i].name) o.fail("after", "a service cannot wait for itself");
    }
  }
  std::map<std::string, int> state;  // 1 visiting, 2 done
  std::function<void(const ServiceSpec&, std::size_t)> visit = [&](const ServiceSpec& s,
                                                                   std::size_t i) {
    state[s.name] = 1;
    for (const auto& a : s.after) {
      const auto it = std::find_if(d.services.begin(), d.services.end(),
                                   [&](const ServiceSpec& x) { return x.name == a; });
      if (state[a] == 1)
        Obj(r.at("services")[i], path, "services[" + std::to_string(i) + "]")
            .fail("after", "cycle through \"" + a + "\"");
      if (state[a] == 0) visit(*it, static_cast<std::size_t>(it - d.services.begin()));
    }
    state[s.name] = 2;
  };
  for (std::size_t i = 0; i < d.services.size(); ++i) {
    if (state[d.services[i].name] == 0) visit(d.services[i], i);
  }
  d.containers = parse_containers(r, d.services);
  return d;
}

std::vector<std::string> list_deployments(const std::string& root) {
  std::vector<std::string> out;
  std::error_code ec;
  for (const auto& e : fs::directory_iterator(fs::path(root) / "deploy" / "deployments", ec)) {
    if (e.path().extension() == ".json") out.push_back(e.path().stem().string());
  }
  std::sort(out.begin(), out.end());
  return out;
}

std::string find_deployment(const std::string& name_or_path, const std::string& root) {
  std::error_code ec;
  if (fs::is_regular_file(name_or_path, ec)) return name_or_path;
  const fs::path p = fs::path(root) / "deploy" / "deployments" / (name_or_path + ".json");
  if (fs::is_regular_file(p, ec)) return p.string();
  std::string known;
  for (const auto& n : list_deployments(root)) known += (known.empty() ? "" : ", ") + n;
  throw DeploymentError("no deployment \"" + name_or_path + "\": neither a file nor " + p.string() +
                        " (known: " + (known.empty() ? "none" : known) + ")");
}

}  // namespace hasel::deploy
