// The launch plan of a deployment (make_plan, plan_json) and the Cyclone XML of its network
// (cyclone_xml): what `hasel launch` and the compose generator run. Loading and checking the
// deployment file is in deployment.cpp.
#include <algorithm>
#include <filesystem>
#include <map>
#include <set>
#include <string>

#include "hasel/deploy/deployment.hpp"
#include "names.hpp"

namespace hasel::deploy {
namespace {

namespace fs = std::filesystem;
using names::is_token;
using names::is_xml_safe;
using nlohmann::json;

// ${var} replaced by vars[var] ($$ is a literal $); load_deployment checked every name.
std::string expand(const std::string& s, const std::map<std::string, std::string>& vars) {
  std::string out;
  for (std::size_t p = 0; p < s.size();) {
    if (s[p] == '$' && p + 1 < s.size() && s[p + 1] == '$') {
      out += '$';
      p += 2;
    } else if (s[p] == '$' && p + 1 < s.size() && s[p + 1] == '{') {
      const auto e = s.find('}', p);
      out += vars.at(s.substr(p + 2, e - p - 2));
      p = e + 1;
    } else {
      out += s[p++];
    }
  }
  return out;
}

}  // namespace

std::string cyclone_xml(const NetworkSpec& n, const std::string& tag) {
  // Same element order as hasel::dds::loopback_config_xml, so the default is byte-identical.
  std::ostringstream x;
  x << "<CycloneDDS><Domain Id=\"any\">"
    << "<General>"
    << "<Interfaces><NetworkInterface name=\"" << n.interface << "\"/></Interfaces>"
    << "<AllowMulticast>" << (n.allow_multicast ? "true" : "false") << "</AllowMulticast>"
    << "<DontRoute>" << (n.dont_route ? "true" : "false") << "</DontRoute>"
    << "</General>"
    << "<Discovery>"
    << "<ParticipantIndex>auto</ParticipantIndex>"
    << "<MaxAutoParticipantIndex>" << n.max_participant_index << "</MaxAutoParticipantIndex>";
  if (!n.peers.empty()) {
    x << "<Peers>";
    for (const auto& p : n.peers) x << "<Peer Address=\"" << p << "\"/>";
    x << "</Peers>";
  }
  if (!tag.empty()) x << "<Tag>" << tag << "</Tag>";
  x << "</Discovery>"
    << "</Domain></CycloneDDS>";
  return x.str();
}

namespace {
/// Replaces the processes of each container's services by one `hasel container` process.
void compose_containers(const Deployment& d, Plan& p) {
  if (d.containers.empty()) return;
  if (!p.security_dir.empty())
    throw DeploymentError("deployment " + d.name + " (" + d.file +
                          "): its \"containers\" cannot run under DDS Security (Cyclone 0.10 "
                          "configures it per domain instance: one identity per process); launch "
                          "it with --processes (every service a process of its own)");
  for (const auto& c : d.containers) {
    ProcessPlan cp;
    cp.name = c.name;
    cp.program = "hasel";
    cp.args = {"container", "--services", "", "--stop-grace", ""};
    std::ostringstream grace;
    grace << p.stop_grace_s;
    cp.args[4] = grace.str();
    std::vector<std::string> programs;
    bool ends = false, until = false;
    std::size_t at = p.processes.size();
    for (const auto& m : c.services) {
      const auto it = std::find_if(p.processes.begin(), p.processes.end(),
                                   [&](const ProcessPlan& x) { return x.name == m; });
      at = std::min(at, static_cast<std::size_t>(it - p.processes.begin()));
      programs.push_back(it->program);
      cp.component_configs.push_back(it->config);
      cp.args.insert(cp.args.end(), {"--for", it->program});
      cp.args.insert(cp.args.end(), it->args.begin(), it->args.end());
      for (const auto& a : it->after) {
        const bool inside = std::find(c.services.begin(), c.services.end(), a) != c.services.end();
        if (!inside && std::find(cp.after.begin(), cp.after.end(), a) == cp.after.end())
          cp.after.push_back(a);
      }
      for (const auto& [k, v] : it->env) cp.env[k] = v;
      ends = ends || it->exit == ExitRole::kEndsRun;
      until = until || it->exit == ExitRole::kUntilStopped;
      cp.volumes.insert(cp.volumes.end(), it->volumes.begin(), it->volumes.end());
      cp.devices.insert(cp.devices.end(), it->devices.begin(), it->devices.end());
      cp.privileged = cp.privileged || it->privileged;
    }
    // The components by program name: `hasel container` knows the services by program.
    std::string progs;
    for (const auto& pr : programs) progs += (progs.empty() ? "" : ",") + pr;
    cp.args[2] = progs;
    cp.components = c.services;
    cp.component_programs = programs;
    cp.exit = ends ? ExitRole::kEndsRun : until ? ExitRole::kUntilStopped : ExitRole::kFollowsRun;
    std::vector<ProcessPlan> kept;
    for (std::size_t i = 0; i < p.processes.size(); ++i) {
      if (i == at) kept.push_back(cp);
      if (std::find(c.services.begin(), c.services.end(), p.processes[i].name) == c.services.end())
        kept.push_back(std::move(p.processes[i]));
    }
    // Others waiting for a service of the container now wait for the container.
    for (auto& k : kept) {
      std::vector<std::string> after;
      for (const auto& a : k.after) {
        const bool inside = std::find(c.services.begin(), c.services.end(), a) != c.services.end();
        const std::string& w = inside ? c.name : a;
        if (std::find(after.begin(), after.end(), w) == after.end()) after.push_back(w);
      }
      k.after = std::move(after);
    }
    p.processes = std::move(kept);
  }
}
}  // namespace

Plan make_plan(const Deployment& d, const std::string& root_in, const Overrides& o) {
  Plan p;
  p.deployment = d.name;
  p.file = d.file;
  p.description = d.description;
  p.root = fs::absolute(root_in).lexically_normal().string();
  while (p.root.size() > 1 && p.root.back() == '/') p.root.pop_back();
  p.domain_id = o.domain_id.value_or(d.domain_id);
  if (o.tag && !o.tag->empty() && !is_token(*o.tag))
    throw DeploymentError("--tag \"" + *o.tag + "\" may only use [A-Za-z0-9_.-]");
  p.tag = o.tag.value_or(d.tag);
  p.partition = d.partition;
  p.network = d.network;
  p.cyclone_xml = cyclone_xml(d.network, p.tag);
  p.startup_timeout_s = d.startup_timeout_s;
  p.end_grace_s = d.end_grace_s;
  p.stop_grace_s = d.stop_grace_s;
  p.health = d.health;
  p.security = d.security;
  p.security_dir = o.security_dir;
  if (p.security == SecurityMode::kRequired && p.security_dir.empty() && !o.allow_missing_security)
    throw DeploymentError(
        "deployment " + d.name + " (" + d.file +
        ") requires DDS Security: pass --security DIR (made by `hasel security init DIR`)");
  if (!p.security_dir.empty() && !is_xml_safe(p.security_dir))
    throw DeploymentError("--security \"" + p.security_dir + "\": not a usable path");
  if (!p.security_dir.empty() || p.security == SecurityMode::kRequired) {
    const auto too_big = [](int id) { return id > 230; };
    bool big = too_big(p.domain_id);
    for (const auto& s : d.services)
      big = big || (!o.domain_id && s.domain_id && too_big(*s.domain_id));
    if (big)
      throw DeploymentError(
          "deployment " + d.name +
          ": DDS Security needs domain ids in 0..230 (Cyclone 0.10's access control)");
  }

  std::map<std::string, std::string> vars = {
      {"deployment", d.name}, {"domain", std::to_string(p.domain_id)},
      {"tag", p.tag},         {"partition", d.partition},
      {"service", ""},        {"run_dir", ""}};
  p.run_dir = o.run_dir ? *o.run_dir : expand(d.run_dir, vars);
  vars["run_dir"] = p.run_dir;
  const auto rel = [&](const std::string& abs) {  // paths inside the root as the processes see them
    const fs::path r = fs::path(abs).lexically_relative(p.root);
    if (r.empty() || *r.begin() == "..") return abs;
    return r.string();
  };

  if (!o.only.empty() && std::none_of(d.services.begin(), d.services.end(),
                                      [&](const ServiceSpec& s) { return s.name == o.only; })) {
    std::string names;
    for (const auto& s : d.services) names += (names.empty() ? "" : ", ") + s.name;
    throw DeploymentError(d.file + ": --only " + o.only + ": no such service (services: " + names +
                          ")");
  }
  p.only = !o.only.empty();

  // Start order: a stable topological sort on `after` (the file order where it allows).
  std::vector<const ServiceSpec*> order;
  std::set<std::string> placed;
  while (order.size() < d.services.size()) {
    for (const auto& s : d.services) {
      if (placed.count(s.name)) continue;
      if (std::all_of(s.after.begin(), s.after.end(),
                      [&](const std::string& a) { return placed.count(a) > 0; })) {
        order.push_back(&s);
        placed.insert(s.name);
        break;
      }
    }
  }
  for (const ServiceSpec* s : order) {
    if (p.only && s->name != o.only) continue;
    vars["service"] = s->name;
    ProcessPlan pp;
    pp.name = s->name;
    pp.program = s->program;
    pp.config = s->config.empty() ? "" : rel(s->config);
    const int domain = o.domain_id ? *o.domain_id : s->domain_id.value_or(d.domain_id);
    if (s->standard_args) {
      if (!pp.config.empty()) pp.args.insert(pp.args.end(), {"--config", pp.config});
      pp.args.insert(pp.args.end(), {"--domain", std::to_string(domain)});
      if (!p.tag.empty()) pp.args.insert(pp.args.end(), {"--tag", p.tag});
      for (const auto& part : s->partitions.value_or(std::vector<std::string>{d.partition}))
        pp.args.insert(pp.args.end(), {"--partition", part});
    }
    vars["domain"] = std::to_string(domain);
    for (const auto& a : s->args) pp.args.push_back(expand(a, vars));
    vars["domain"] = std::to_string(p.domain_id);
    for (const auto& [k, v] : d.env) pp.env[k] = expand(v, vars);
    for (const auto& [k, v] : s->env) pp.env[k] = expand(v, vars);
    // DDS Security: each service only its own identity's folder (dds::identity_folder_files),
    // never the folder of every key.
    if (!p.security_dir.empty())
      pp.env["HASEL_SECURITY_IDENTITY_DIR"] = (fs::path(p.security_dir) / s->program).string();
    // The real-time options reach the five services (not the recorder: an observer never
    // competes with the loop for the CPU).
    static const std::set<std::string> kLoop = {"reference_generator", "sensor_acquisition",
                                                "controller", "amplifier_output",
                                                "plant_simulator"};
    if (d.realtime.any() && kLoop.count(s->program))
      pp.env[kRealtimeEnv] = to_json(d.realtime).dump();
    if (!p.only) pp.after = s->after;
    pp.ready_file = expand(s->ready_file, vars);
    pp.exit = s->exit;
    for (const auto& v : s->volumes) pp.volumes.push_back(expand(v, vars));
    pp.devices = s->devices;
    pp.privileged = s->privileged;
    p.processes.push_back(std::move(pp));
  }
  if (!p.only && !o.processes) compose_containers(d, p);
  return p;
}

nlohmann::json plan_json(const Plan& p, const std::string& cyclone_uri,
                         const std::map<std::string, std::string>& executables) {
  json j = {{"schema", "hasel-launch-plan/1"},
            {"deployment", p.deployment},
            {"file", p.file},
            {"working_dir", p.root},
            {"run_dir", p.run_dir},
            {"domain_id", p.domain_id},
            {"tag", p.tag},
            {"partition", p.partition},
            {"interface", p.network.interface},
            {"cyclone_xml", p.cyclone_xml},
            {"startup_timeout_s", p.startup_timeout_s},
            {"end_grace_s", p.end_grace_s},
            {"stop_grace_s", p.stop_grace_s},
            {"security", p.security == SecurityMode::kRequired ? "required" : "optional"},
            {"security_dir", p.security_dir},
            {"services", json::array()}};
  for (const auto& s : p.processes) {
    json cmd = json::array({s.program});
    for (const auto& a : s.args) cmd.push_back(a);
    json env = s.env;
    env["CYCLONEDDS_URI"] = cyclone_uri;
    const auto exe = executables.find(s.name);
    json entry = {{"name", s.name},
                  {"program", s.program},
                  {"executable", exe == executables.end() ? json() : json(exe->second)},
                  {"command", cmd},
                  {"config", s.config},
                  {"environment", env},
                  {"after", s.after},
                  {"ready_file", s.ready_file},
                  {"exit", to_string(s.exit)}};
    if (!s.components.empty()) entry["components"] = s.components;
    j["services"].push_back(std::move(entry));
  }
  return j;
}

}  // namespace hasel::deploy
