// The committed compose files (deploy/compose/<name>/): up to date with the generator, in
// agreement with what `hasel launch` runs (its --dry-run plan: same services, commands, configs,
// environment, Cyclone XML, start order), and valid for Debian's docker-compose (v1) when it is
// installed. The compose files are read with a tiny reader of the YAML subset the generator
// writes (block mappings, JSON leaf values), independent of the generator's code.
#include <gtest/gtest.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <stdexcept>

#include "hasel/deploy/compose.hpp"
#include "hasel/deploy/deployment.hpp"
#include "hasel/deploy/process.hpp"
#include "hasel_cli.hpp"

namespace fs = std::filesystem;
using nlohmann::json;

namespace {

const std::string kSrc = HASEL_SOURCE_DIR;
const std::string kImageRoot = "/opt/hasel-rig";

void undollar(json& v) {  // compose writes a literal "$" as "$$"
  if (v.is_string()) {
    std::string s = v.get<std::string>(), o;
    for (std::size_t i = 0; i < s.size(); ++i) {
      o += s[i];
      if (s[i] == '$' && i + 1 < s.size() && s[i + 1] == '$') ++i;
    }
    v = o;
  } else if (v.is_structured()) {
    for (auto& x : v) undollar(x);
  }
}

/// The YAML subset of the generator: "key:" opens a block mapping indented deeper,
/// "key: <JSON>" is a leaf; '#' lines are comments. Anything else throws.
json read_compose(const std::string& text) {
  json root = json::object();
  std::vector<std::pair<int, json*>> stack{{-1, &root}};
  int n = 0;
  for (const auto& line : hasel_test::lines_of(text)) {
    ++n;
    const auto first = line.find_first_not_of(' ');
    if (first == std::string::npos || line[first] == '#') continue;
    const int indent = static_cast<int>(first);
    const auto colon = line.find(':', first);
    if (colon == std::string::npos)
      throw std::runtime_error("line " + std::to_string(n) + ": no key");
    const std::string key = line.substr(first, colon - first);
    if (key.find_first_of("\"'[{- ") == 0 || key.find(' ') != std::string::npos)
      throw std::runtime_error("line " + std::to_string(n) + ": unsupported key '" + key + "'");
    while (indent <= stack.back().first) stack.pop_back();
    json& parent = *stack.back().second;
    if (parent.contains(key))
      throw std::runtime_error("line " + std::to_string(n) + ": duplicate " + key);
    const std::string rest = line.substr(colon + 1);
    if (rest.find_first_not_of(' ') == std::string::npos) {
      parent[key] = json::object();
      stack.push_back({indent, &parent[key]});
    } else {
      if (rest[0] != ' ')
        throw std::runtime_error("line " + std::to_string(n) + ": no space after ':'");
      json v = json::parse(rest);  // throws on anything but one JSON value
      undollar(v);
      parent[key] = v;
    }
  }
  return root;
}

std::string strip_comment(const std::string& xml) {  // the generated file: a comment line + the XML
  const auto e = xml.find("-->\n");
  std::string s = e == std::string::npos ? xml : xml.substr(e + 4);
  while (!s.empty() && s.back() == '\n') s.pop_back();
  return s;
}

// A secured deployment's plan with the material where compose mounts it in the containers.
json dry_run(const std::string& name, const fs::path& log) {
  std::vector<std::string> args = {"launch", name, "--dry-run"};
  const auto d = hasel::deploy::load_deployment(hasel::deploy::find_deployment(name, kSrc));
  if (d.security == hasel::deploy::SecurityMode::kRequired)
    args.insert(args.end(), {"--security", hasel::deploy::ComposeOptions{}.security_mount});
  const auto r = hasel_test::run_hasel(args, log.string(), 60);
  if (r.status != 0) throw std::runtime_error("hasel launch --dry-run " + name + ": " + r.output);
  return json::parse(r.output);
}

fs::path tmp(const std::string& n) {
  return fs::temp_directory_path() / ("deploy_compose_" + std::to_string(getpid()) + "_" + n);
}

}  // namespace

TEST(ComposeFiles, UpToDateWithTheGenerator) {
  const auto r =
      hasel_test::run_hasel({"compose", "--all", "--check"}, tmp("check.log").string(), 60);
  EXPECT_EQ(r.status, 0) << r.output << "\nregenerate with: hasel compose --all";
  for (const auto& n : hasel::deploy::list_deployments(kSrc)) {
    EXPECT_TRUE(fs::exists(fs::path(kSrc) / "deploy/compose" / n / "docker-compose.yml")) << n;
    EXPECT_TRUE(fs::exists(fs::path(kSrc) / "deploy/compose" / n / "cyclonedds.xml")) << n;
  }
  // -o writes the pair elsewhere, with paths relative to that place.
  const fs::path out = tmp("out");
  fs::create_directories(out);
  const auto w = hasel_test::run_hasel(
      {"compose", "sim", "-o", (out / "docker-compose.yml").string()}, tmp("w.log").string(), 60);
  ASSERT_EQ(w.status, 0) << w.output;
  const json c = read_compose(hasel_test::slurp((out / "docker-compose.yml").string()));
  EXPECT_EQ(c["services"]["controller"]["build"]["context"],
            fs::path(kSrc).lexically_normal().lexically_relative(out).string());
  EXPECT_TRUE(fs::exists(out / "cyclonedds.xml"));
  fs::remove_all(out);
}

TEST(ComposeFiles, AgreeWithTheLauncherPlan) {
  for (const auto& name : hasel::deploy::list_deployments(kSrc)) {
    SCOPED_TRACE(name);
    const fs::path dir = fs::path(kSrc) / "deploy/compose" / name;
    const json c = read_compose(hasel_test::slurp((dir / "docker-compose.yml").string()));
    const json plan = dry_run(name, tmp(name + ".log"));
    ASSERT_TRUE(c.contains("services")) << c.dump();
    const json& cs = c["services"];
    // Same service set.
    std::set<std::string> a, b;
    for (const auto& [k, v] : cs.items()) a.insert(k);
    for (const auto& s : plan["services"]) b.insert(s["name"].get<std::string>());
    EXPECT_EQ(a, b);
    // The Cyclone XML beside the compose file is the launcher's.
    EXPECT_EQ(strip_comment(hasel_test::slurp((dir / "cyclonedds.xml").string())),
              plan["cyclone_xml"]);
    EXPECT_NE(plan["cyclone_xml"].get<std::string>().find(
                  "<NetworkInterface name=\"" + plan["interface"].get<std::string>() + "\"/>"),
              std::string::npos);
    EXPECT_EQ(plan["working_dir"], fs::path(kSrc).lexically_normal().string());
    int realtime_services = 0;
    for (const auto& s : plan["services"]) {
      const std::string n = s["name"];
      SCOPED_TRACE(n);
      ASSERT_TRUE(cs.contains(n));
      const json& x = cs[n];
      // Same command (relative paths: both run in the source root).
      EXPECT_EQ(x["command"], s["command"]);
      EXPECT_EQ(x["working_dir"], kImageRoot);
      EXPECT_EQ(x["network_mode"], "host");
      // Same config file, named in the command after --config.
      if (!s["config"].get<std::string>().empty()) {
        const auto& cmd = x["command"];
        bool found = false;
        for (std::size_t i = 0; i + 1 < cmd.size(); ++i)
          found = found || (cmd[i] == "--config" && cmd[i + 1] == s["config"]);
        EXPECT_TRUE(found) << cmd.dump();
      }
      // Same environment, except where CYCLONEDDS_URI points: the mounted generated XML.
      json env_c = x["environment"], env_p = s["environment"];
      ASSERT_TRUE(env_c.contains("CYCLONEDDS_URI"));
      const std::string uri = env_c["CYCLONEDDS_URI"];
      ASSERT_EQ(uri.rfind("file://", 0), 0u) << uri;
      bool mounted = false;
      for (const auto& v : x["volumes"])
        mounted = mounted || v == "./cyclonedds.xml:" + uri.substr(7) + ":ro";
      EXPECT_TRUE(mounted) << x["volumes"].dump();
      EXPECT_EQ(env_p["CYCLONEDDS_URI"].get<std::string>().rfind("file://", 0), 0u);
      env_c.erase("CYCLONEDDS_URI");
      env_p.erase("CYCLONEDDS_URI");
      EXPECT_EQ(env_c, env_p);
      // Start order: depends_on = after; readiness = the ready file.
      std::set<std::string> deps, after;
      if (x.contains("depends_on")) {
        for (const auto& [k, v] : x["depends_on"].items()) {
          deps.insert(k);
          const bool healthy = v["condition"] == "service_healthy";
          EXPECT_EQ(healthy, !cs[k].value("healthcheck", json()).is_null()) << k;
        }
      }
      for (const auto& d : s["after"]) after.insert(d.get<std::string>());
      EXPECT_EQ(deps, after);
      if (!s["ready_file"].get<std::string>().empty()) {
        EXPECT_EQ(x["healthcheck"]["test"], json({"CMD", "test", "-f", s["ready_file"]}));
      } else {
        EXPECT_FALSE(x.contains("healthcheck"));
      }
      // The run folder is mounted where the commands expect it.
      const std::string run = plan["run_dir"];
      const std::string run_c = fs::path(run).is_absolute() ? run : kImageRoot + "/" + run;
      bool run_mounted = false;
      for (const auto& v : x["volumes"]) {
        const std::string m = v;
        run_mounted = run_mounted ||
                      (m.size() > run_c.size() &&
                       m.compare(m.size() - run_c.size() - 1, std::string::npos, ":" + run_c) == 0);
      }
      EXPECT_TRUE(run_mounted) << x["volumes"].dump();
      EXPECT_EQ(x["stop_signal"], "SIGINT");
      // A service under the real-time options gets the capabilities they need; no other.
      if (env_p.contains("HASEL_REALTIME")) {
        ++realtime_services;
        EXPECT_EQ(x.value("cap_add", json()), json({"SYS_NICE", "IPC_LOCK"}));
      } else {
        EXPECT_FALSE(x.contains("cap_add")) << x["cap_add"].dump();
      }
    }
    if (name == "sim-realtime-rt") {
      EXPECT_EQ(realtime_services, 5);  // the recorder has none
    }
  }
}

TEST(ComposeFiles, ValidForDockerCompose) {
  const std::string exe = hasel::deploy::find_executable("docker-compose", "");
  if (exe.empty())
    GTEST_SKIP()
        << "docker-compose not installed (Debian: apt-get install docker-compose; it is in "
           "tools/setup_common.sh): the compose files are not validated";
  for (const auto& name : hasel::deploy::list_deployments(kSrc)) {
    SCOPED_TRACE(name);
    const fs::path f = fs::path(kSrc) / "deploy/compose" / name / "docker-compose.yml";
    hasel::deploy::ProcessSpec spec;
    spec.name = "docker-compose";
    spec.exe = exe;
    spec.args = {"-f", f.string(), "config", "-q"};
    spec.log_file = tmp(name + ".dc.log").string();
    spec.env["DOCKER_HOST"] = "unix:///nonexistent/docker.sock";  // proves no engine is needed
    hasel::deploy::ChildProcess c(spec);
    const auto st = c.wait(120);
    ASSERT_TRUE(st.has_value()) << "docker-compose config did not finish";
    EXPECT_EQ(*st, 0) << hasel_test::slurp(spec.log_file);
  }
  // And it does reject a broken file (the check is not vacuous).
  const fs::path bad = tmp("bad");
  fs::create_directories(bad);
  std::string text =
      hasel_test::slurp((fs::path(kSrc) / "deploy/compose/sim/docker-compose.yml").string());
  text.replace(text.find("network_mode:"), 13, "network_mod:");
  std::ofstream(bad / "docker-compose.yml") << text;
  hasel::deploy::ProcessSpec spec;
  spec.name = "docker-compose";
  spec.exe = exe;
  spec.args = {"-f", (bad / "docker-compose.yml").string(), "config", "-q"};
  spec.log_file = (bad / "dc.log").string();
  hasel::deploy::ChildProcess c(spec);
  const auto st = c.wait(120);
  ASSERT_TRUE(st.has_value());
  EXPECT_NE(*st, 0);
  EXPECT_NE(hasel_test::slurp(spec.log_file).find("network_mod"), std::string::npos);
  fs::remove_all(bad);
}
