// Deployment files: the shipped ones load and plan; every kind of mistake is reported with the
// file and the key; the plan's standard arguments, overrides and start order; the Cyclone XML
// of the default network is exactly what the services build in code.
#include <gtest/gtest.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <functional>
#include <nlohmann/json.hpp>

#include "hasel/dds/domain_participant.hpp"
#include "hasel/deploy/deployment.hpp"
#include "hasel_cli.hpp"

namespace fs = std::filesystem;
using nlohmann::json;
using namespace hasel;

namespace {

const std::string kSrc = HASEL_SOURCE_DIR;

struct TempDir : hasel_test::TempDir {
  TempDir() : hasel_test::TempDir("deploy_test") {}
};

json sim_json() { return json::parse(hasel_test::slurp(kSrc + "/deploy/deployments/sim.json")); }

/// sim.json with its config paths made absolute, so a copy works from any folder.
json portable_sim() {
  json j = sim_json();
  for (auto& s : j["services"]) {
    if (s.contains("config"))
      s["config"] = (fs::path(kSrc) / "deploy/deployments" / s["config"].get<std::string>())
                        .lexically_normal()
                        .string();
  }
  return j;
}

std::string write(const fs::path& p, const std::string& text) {
  std::ofstream(p) << text;
  return p.string();
}

/// The message of the DeploymentError thrown by loading `text` from `file`, or "".
std::string load_error(const std::string& file, const std::string& text) {
  write(file, text);
  try {
    deploy::load_deployment(file);
  } catch (const deploy::DeploymentError& e) {
    return e.what();
  }
  return "";
}

}  // namespace

// The deployments that can reach hardware run secured: no plan without the material, and with
// it every process gets its own identity's folder; the simulations run open unless given the
// material.
TEST(DeploymentFile, HardwareDeploymentsRequireSecurity) {
  for (const char* n : {"rig", "rig-emulated", "shadow"}) {
    SCOPED_TRACE(n);
    const auto d = deploy::load_deployment(deploy::find_deployment(n, kSrc));
    EXPECT_EQ(d.security, deploy::SecurityMode::kRequired);
    EXPECT_THROW(deploy::make_plan(d, kSrc), deploy::DeploymentError);
    deploy::Overrides o;
    o.security_dir = "/tmp/hasel-security";
    // Each process only its own identity's folder (named after its program), never the
    // folder of every identity's key.
    for (const auto& s : deploy::make_plan(d, kSrc, o).processes) {
      EXPECT_EQ(s.env.count("HASEL_SECURITY_DIR"), 0u) << s.name;
      ASSERT_TRUE(s.env.count("HASEL_SECURITY_IDENTITY_DIR")) << s.name;
      EXPECT_EQ(s.env.at("HASEL_SECURITY_IDENTITY_DIR"), "/tmp/hasel-security/" + s.program)
          << s.name;
    }
  }
  for (const char* n : {"sim", "sim-realtime"}) {
    SCOPED_TRACE(n);
    const auto d = deploy::load_deployment(deploy::find_deployment(n, kSrc));
    EXPECT_EQ(d.security, deploy::SecurityMode::kOptional);
    for (const auto& s : deploy::make_plan(d, kSrc).processes) {
      EXPECT_EQ(s.env.count("HASEL_SECURITY_DIR"), 0u) << s.name;
      EXPECT_EQ(s.env.count("HASEL_SECURITY_IDENTITY_DIR"), 0u) << s.name;
    }
  }
}

// The `realtime` section reaches the five services (HASEL_REALTIME, as JSON), never the
// recorder; a bad value is named with the file and the key.
TEST(DeploymentFile, RealtimeOptionsReachTheServicesOnly) {
  const auto d = deploy::load_deployment(deploy::find_deployment("sim-realtime-rt", kSrc));
  EXPECT_EQ(d.realtime.policy, deploy::SchedPolicy::kFifo);
  EXPECT_TRUE(d.realtime.mlockall);
  EXPECT_EQ(d.realtime.timer, deploy::TimerKind::kClockNanosleep);
  EXPECT_TRUE(d.realtime.keep_cpus_awake);
  size_t with = 0;
  for (const auto& p : deploy::make_plan(d, kSrc).processes) {
    if (p.program == "recorder") {
      EXPECT_EQ(p.env.count(deploy::kRealtimeEnv), 0u);
      continue;
    }
    ASSERT_EQ(p.env.count(deploy::kRealtimeEnv), 1u) << p.name;
    const auto rt = deploy::parse_realtime(json::parse(p.env.at(deploy::kRealtimeEnv)));
    EXPECT_EQ(rt.policy, deploy::SchedPolicy::kFifo) << p.name;
    EXPECT_EQ(rt.priority, d.realtime.priority) << p.name;
    EXPECT_TRUE(rt.keep_cpus_awake) << p.name;
    ++with;
  }
  EXPECT_EQ(with, 5u);
  for (const auto& p :
       deploy::make_plan(deploy::load_deployment(kSrc + "/deploy/deployments/sim-realtime.json"),
                         kSrc)
           .processes)
    EXPECT_EQ(p.env.count(deploy::kRealtimeEnv), 0u) << p.name;
  TempDir t;
  const std::string f = (t.path / "rt.json").string();
  for (const auto& [section, key] : std::vector<std::pair<json, std::string>>{
           {{{"policy", "deadline"}}, "realtime.policy"},
           {{{"priority", 0}}, "realtime.priority"},
           {{{"priority", 100}}, "realtime.priority"},
           {{{"mlockall", "yes"}}, "realtime.mlockall"},
           {{{"cpus", {-1}}}, "realtime.cpus"},
           {{{"timer", "busy"}}, "realtime.timer"},
           {{{"keep_cpus_awake", 1}}, "realtime.keep_cpus_awake"},
           {{{"prio", 5}}, "realtime.prio"}}) {
    json j = portable_sim();
    j["realtime"] = section;
    EXPECT_NE(load_error(f, j.dump()).find(f + ": key '" + key + "'"), std::string::npos)
        << section.dump() << ": " << load_error(f, j.dump());
  }
}

TEST(DeploymentFile, ShippedDeploymentsLoadAndPlan) {
  const auto names = deploy::list_deployments(kSrc);
  for (const char* n : {"sim", "sim-realtime", "rig-emulated", "rig", "shadow"}) {
    EXPECT_NE(std::find(names.begin(), names.end(), n), names.end()) << "missing deployment " << n;
  }
  for (const auto& n : names) {
    SCOPED_TRACE(n);
    const auto d = deploy::load_deployment(deploy::find_deployment(n, kSrc));
    deploy::Overrides o;
    if (d.security == deploy::SecurityMode::kRequired) o.security_dir = "/tmp/hasel-security";
    const auto p = deploy::make_plan(d, kSrc, o);
    // A container replaces its services by one process.
    std::size_t composed = 0;
    for (const auto& c : d.containers) composed += c.services.size() - 1;
    EXPECT_EQ(p.processes.size(), d.services.size() - composed);
    EXPECT_EQ(p.network.interface, "lo");
    for (const auto& s : p.processes) {
      EXPECT_FALSE(fs::path(s.config).is_absolute())
          << s.name << ": config outside the source tree";
      if (!s.config.empty()) {
        EXPECT_TRUE(fs::exists(fs::path(kSrc) / s.config)) << s.config;
      }
    }
  }
}

TEST(DeploymentFile, ErrorsNameFileAndKey) {
  TempDir t;
  const std::string f = (t.path / "bad.json").string();
  struct Case {
    std::string what, key, problem;
    std::function<void(json&)> edit;
  };
  const std::vector<Case> cases = {
      {"unknown top-level key", "domian_id", "unknown key", [](json& j) { j["domian_id"] = 3; }},
      {"missing domain", "domain_id", "missing", [](json& j) { j.erase("domain_id"); }},
      {"domain out of range", "domain_id", "outside [0, 232]",
       [](json& j) { j["domain_id"] = 300; }},
      {"domain of the wrong type", "domain_id", "expected an integer",
       [](json& j) { j["domain_id"] = "42"; }},
      {"schema", "schema", "expected \"hasel-deployment/1\"", [](json& j) { j["schema"] = "x/2"; }},
      {"partition", "partition", "may only use", [](json& j) { j["partition"] = "si m"; }},
      {"interface", "network.interface", "not an interface name",
       [](json& j) { j["network"]["interface"] = "<lo>"; }},
      {"no peers without multicast", "network.peers", "unicast peer",
       [](json& j) { j["network"]["peers"] = json::array(); }},
      {"missing config file", "services[1].config", "not found",
       [](json& j) { j["services"][1]["config"] = "/nonexistent/rig.json"; }},
      {"unknown service key", "services[2].confg", "unknown key",
       [](json& j) { j["services"][2]["confg"] = "x"; }},
      {"bad exit role", "services[5].exit", "ends_run",
       [](json& j) { j["services"][5]["exit"] = "finishes"; }},
      {"after an unknown service", "services[3].after", "no service named \"recordr\"",
       [](json& j) { j["services"][3]["after"] = {"recordr"}; }},
      {"cycle", "after", "cycle", [](json& j) { j["services"][0]["after"] = {"plant_simulator"}; }},
      {"duplicate name", "services[3].name", "duplicate service \"controller\"",
       [](json& j) { j["services"][2]["name"] = "controller"; }},
      {"unknown variable", "services[0].args[1]", "unknown variable ${rundir}",
       [](json& j) { j["services"][0]["args"][1] = "${rundir}/x.db"; }},
      {"CYCLONEDDS_URI in env", "services[4].env.CYCLONEDDS_URI", "network",
       [](json& j) {
         j["services"][4]["env"] = {{"CYCLONEDDS_URI", "file:///x.xml"}};
       }},
      {"env value type", "env.X", "expected a string",
       [](json& j) {
         j["env"] = {{"X", 1}};
       }},
      {"services empty", "services", "non-empty", [](json& j) { j["services"] = json::array(); }},
      {"service name", "services[1].name", "not a service name",
       [](json& j) { j["services"][1]["name"] = "Ref Gen"; }},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.what);
    json j = portable_sim();
    c.edit(j);
    const std::string msg = load_error(f, j.dump(2));
    ASSERT_FALSE(msg.empty()) << "no error";
    EXPECT_EQ(msg.rfind(f + ": ", 0), 0u) << msg;
    if (c.key != "after") {
      EXPECT_NE(msg.find("key '" + c.key + "'"), std::string::npos) << msg;
    }
    EXPECT_NE(msg.find(c.problem), std::string::npos) << msg;
  }
  // JSON syntax: file and line.
  const std::string msg =
      load_error(f, "{\n  \"schema\": \"hasel-deployment/1\",\n  \"domain_id\": 4 2\n}\n");
  EXPECT_NE(msg.find(f + ":3: invalid JSON"), std::string::npos) << msg;
  // Unknown deployment name: lists the known ones.
  try {
    deploy::find_deployment("no-such-deployment", kSrc);
    FAIL() << "no error";
  } catch (const deploy::DeploymentError& e) {
    EXPECT_NE(std::string(e.what()).find("known: "), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("sim"), std::string::npos) << e.what();
  }
}

TEST(DeploymentPlan, StandardArgsVariablesAndOverrides) {
  const auto d = deploy::load_deployment(kSrc + "/deploy/deployments/sim.json");
  const auto p = deploy::make_plan(d, kSrc);
  ASSERT_EQ(p.processes.size(), 6u);
  EXPECT_EQ(p.processes.front().name, "recorder");  // the others wait for it
  EXPECT_EQ(p.run_dir, "results/sim");
  for (const auto& s : p.processes) {
    if (s.name == "controller") {
      EXPECT_EQ(s.args,
                (std::vector<std::string>{"--config", "deploy/services/rig_lockstep.json",
                                          "--domain", "42", "--tag", "sim", "--partition", "sim"}));
      EXPECT_EQ(s.after, std::vector<std::string>{"recorder"});
    }
    if (s.name == "recorder") {
      EXPECT_EQ(s.ready_file, "results/sim/sim.db");
      EXPECT_EQ(s.args[0], "--domain");
      EXPECT_NE(std::find(s.args.begin(), s.args.end(), "results/sim/sim.db"), s.args.end());
      EXPECT_EQ(s.exit, deploy::ExitRole::kUntilStopped);
    }
    if (s.name == "plant_simulator") {
      EXPECT_EQ(s.exit, deploy::ExitRole::kEndsRun);
    }
  }
  deploy::Overrides o;
  o.domain_id = 161;
  o.tag = "t1";
  o.run_dir = "/tmp/x";
  o.only = "plant_simulator";
  const auto q = deploy::make_plan(d, kSrc, o);
  ASSERT_EQ(q.processes.size(), 1u);
  EXPECT_TRUE(q.processes[0].after.empty());
  EXPECT_EQ(q.processes[0].args,
            (std::vector<std::string>{"--config", "deploy/services/rig_lockstep.json", "--domain",
                                      "161", "--tag", "t1", "--partition", "sim"}));
  EXPECT_NE(q.cyclone_xml.find("<Tag>t1</Tag>"), std::string::npos);
  o.only = "recorder";
  EXPECT_EQ(deploy::make_plan(d, kSrc, o).processes[0].ready_file, "/tmp/x/sim.db");
  o.only = "nobody";
  EXPECT_THROW(deploy::make_plan(d, kSrc, o), deploy::DeploymentError);
}

// "containers": the loop's services become one `hasel container` process carrying each one's
// own command line; --processes (Overrides::processes) and --only keep them apart; a container
// is refused under DDS Security.
TEST(DeploymentPlan, ContainersComposeTheirServicesIntoOneProcess) {
  const auto d = deploy::load_deployment(kSrc + "/deploy/deployments/sim-composed.json");
  ASSERT_EQ(d.containers.size(), 1u);
  const auto p = deploy::make_plan(d, kSrc);
  ASSERT_EQ(p.processes.size(), 2u);
  EXPECT_EQ(p.processes[0].name, "recorder");
  const auto& c = p.processes[1];
  EXPECT_EQ(c.name, "loop");
  EXPECT_EQ(c.program, "hasel");
  EXPECT_EQ(c.after, std::vector<std::string>{"recorder"});
  EXPECT_EQ(c.exit, deploy::ExitRole::kEndsRun);  // the plant simulator is inside
  const std::vector<std::string> five = {"reference_generator", "sensor_acquisition", "controller",
                                         "amplifier_output", "plant_simulator"};
  EXPECT_EQ(c.components, five);
  std::vector<std::string> want = {"container", "--services",
                                   "reference_generator,sensor_acquisition,controller,"
                                   "amplifier_output,plant_simulator",
                                   "--stop-grace", "5"};
  for (const auto& s : five) {
    want.insert(want.end(), {"--for", s, "--config", "deploy/services/rig_lockstep.json",
                             "--domain", "42", "--tag", "sim-composed", "--partition", "sim"});
  }
  EXPECT_EQ(c.args, want);
  const json pj = deploy::plan_json(p, "file:///x.xml");
  EXPECT_EQ(pj["services"][1]["components"], json(five));

  deploy::Overrides o;
  o.processes = true;
  EXPECT_EQ(deploy::make_plan(d, kSrc, o).processes.size(), 6u);
  o.processes = false;
  o.only = "controller";
  const auto q = deploy::make_plan(d, kSrc, o);
  ASSERT_EQ(q.processes.size(), 1u);
  EXPECT_EQ(q.processes[0].program, "controller");
  o.only.clear();
  o.security_dir = "/tmp/sec";
  try {
    deploy::make_plan(d, kSrc, o);
    FAIL() << "no error";
  } catch (const deploy::DeploymentError& e) {
    EXPECT_NE(std::string(e.what()).find("--processes"), std::string::npos) << e.what();
  }
}

TEST(DeploymentFile, ContainerErrorsNameFileAndKey) {
  TempDir t;
  const std::string f = (t.path / "bad.json").string();
  const auto with = [](json c) {
    json j = portable_sim();
    j["containers"] = json::array({c});
    return j;
  };
  struct Case {
    std::string what, key, problem;
    json container;
  };
  const std::vector<Case> cases = {
      {"unknown key",
       "containers[0].servics",
       "unknown key",
       {{"name", "loop"}, {"servics", {"controller"}}}},
      {"no services", "containers[0].services", "non-empty", {{"name", "loop"}}},
      {"unknown service",
       "containers[0].services[1]",
       "no service named \"ctl\"",
       {{"name", "loop"}, {"services", {"controller", "ctl"}}}},
      {"the recorder",
       "containers[0].services[0]",
       "cannot be a component",
       {{"name", "loop"}, {"services", {"recorder"}}}},
      {"twice",
       "containers[0].services[1]",
       "already in a container",
       {{"name", "loop"}, {"services", {"controller", "controller"}}}},
      {"name of a service",
       "containers[0].name",
       "already the name",
       {{"name", "controller"}, {"services", {"controller"}}}},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.what);
    const std::string msg = load_error(f, with(c.container).dump(2));
    ASSERT_FALSE(msg.empty()) << "no error";
    EXPECT_NE(msg.find("key '" + c.key + "'"), std::string::npos) << msg;
    EXPECT_NE(msg.find(c.problem), std::string::npos) << msg;
  }
}

TEST(CycloneXml, DefaultNetworkIsWhatTheServicesBuild) {
  dds::LoopbackOptions net;
  net.tag = "sim";
  EXPECT_EQ(deploy::cyclone_xml(deploy::NetworkSpec{}, "sim"), dds::loopback_config_xml(net));
  EXPECT_EQ(deploy::cyclone_xml(deploy::NetworkSpec{}, ""), dds::loopback_config_xml({}));
  deploy::NetworkSpec eth;
  eth.interface = "eth1";
  eth.peers = {"10.0.0.2", "10.0.0.3"};
  eth.dont_route = false;
  const std::string x = deploy::cyclone_xml(eth, "");
  EXPECT_NE(x.find("<NetworkInterface name=\"eth1\"/>"), std::string::npos) << x;
  EXPECT_NE(x.find("<Peer Address=\"10.0.0.3\"/>"), std::string::npos) << x;
}

TEST(LaunchCli, BadDeploymentFileFailsNamingFileAndKey) {
  TempDir t;
  json j = portable_sim();
  j["services"][3]["partitions"] = {"rig", "bad partition"};
  const std::string f = write(t.path / "broken.json", j.dump(2));
  const auto r =
      hasel_test::run_hasel({"launch", f, "--domain", "169"}, (t.path / "out.log").string(), 30);
  EXPECT_NE(r.status, 0) << r.output;
  EXPECT_NE(r.output.find(f + ": key 'services[3].partitions[1]'"), std::string::npos) << r.output;
  EXPECT_EQ(r.output.find("started"), std::string::npos) << "nothing may start: " << r.output;
  const auto c = hasel_test::run_hasel({"compose", f, "-o", (t.path / "c.yml").string()},
                                       (t.path / "out2.log").string(), 30);
  EXPECT_NE(c.status, 0);
  EXPECT_NE(c.output.find(f + ": key 'services[3].partitions[1]'"), std::string::npos) << c.output;
  const auto n =
      hasel_test::run_hasel({"launch", "no-such-deployment"}, (t.path / "out3.log").string(), 30);
  EXPECT_NE(n.status, 0);
  EXPECT_NE(n.output.find("no deployment \"no-such-deployment\""), std::string::npos) << n.output;
}
