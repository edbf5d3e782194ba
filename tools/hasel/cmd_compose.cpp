// hasel compose: writes the docker-compose file of a deployment (deploy/deployments/*.json) and
// the Cyclone XML beside it (see deploy/README.md). The committed ones live in
// deploy/compose/<name>/{docker-compose.yml,cyclonedds.xml}:
//   hasel compose sim                  -> deploy/compose/sim/
//   hasel compose sim -o x/compose.yml -> x/compose.yml + x/cyclonedds.xml (paths relative to x/)
//   hasel compose sim -o -             -> the compose file on stdout
//   hasel compose --all [--check]      every deployment; --check writes nothing and fails when a
//                                      committed file differs from what would be generated.
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <memory>
#include <set>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "commands.hpp"
#include "hasel/deploy/compose.hpp"
#include "hasel/deploy/data_dir.hpp"
#include "hasel/deploy/deployment.hpp"

namespace hasel::cli {
namespace {

namespace fs = std::filesystem;

struct ComposeArgs {
  std::vector<std::string> deployments;
  bool all = false;
  bool check = false;
  std::string output;
  std::string root = deploy::data_dir();
};

std::string slurp(const fs::path& p) {
  std::ifstream in(p);
  if (!in) return {};
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

/// Writes (or, with check, compares) one file; true when it is up to date.
bool emit(const fs::path& p, const std::string& text, bool check) {
  if (check) {
    std::error_code ec;
    if (!fs::exists(p, ec)) {
      std::fprintf(stderr, "compose: missing %s\n", p.string().c_str());
      return false;
    }
    if (slurp(p) != text) {
      std::fprintf(stderr, "compose: stale %s\n", p.string().c_str());
      return false;
    }
    return true;
  }
  fs::create_directories(p.parent_path());
  std::ofstream(p) << text;
  std::printf("compose: wrote %s\n", p.string().c_str());
  return true;
}

int run_compose(const ComposeArgs& a) {
  const std::string root = fs::absolute(a.root).lexically_normal().string();
  std::vector<std::string> names = a.deployments;
  if (a.all) names = deploy::list_deployments(root);
  if (names.empty()) throw std::runtime_error("compose: name a deployment, or pass --all");
  if (!a.output.empty() && names.size() != 1)
    throw std::runtime_error("compose: -o takes one deployment");
  bool ok = true;
  for (const auto& n : names) {
    const std::string file = deploy::find_deployment(n, root);
    const deploy::Deployment d = deploy::load_deployment(file);
    deploy::Overrides o;
    if (d.security == deploy::SecurityMode::kRequired)
      o.security_dir = deploy::ComposeOptions{}.security_mount;
    const deploy::Plan plan = deploy::make_plan(d, root, o);
    if (a.output == "-") {
      deploy::ComposeOptions opt;
      opt.compose_dir = fs::current_path().string();
      std::fputs(deploy::render_compose(plan, opt).c_str(), stdout);
      continue;
    }
    const fs::path out =
        a.output.empty()
            ? fs::path(deploy::compose_dir_of(root, plan.deployment)) / "docker-compose.yml"
            : fs::absolute(a.output).lexically_normal();
    deploy::ComposeOptions opt;
    opt.compose_dir = out.parent_path().string();
    const std::string yml = deploy::render_compose(plan, opt);
    ok = emit(out, yml, a.check) && ok;
    ok = emit(out.parent_path() / opt.cyclone_file, deploy::render_cyclone_file(plan), a.check) &&
         ok;
  }
  if (a.all && a.output.empty()) {  // generated folders whose deployment is gone
    const std::set<std::string> known(names.begin(), names.end());
    std::error_code ec;
    for (const auto& e : fs::directory_iterator(fs::path(root) / "deploy" / "compose", ec)) {
      if (e.is_directory() && !known.count(e.path().filename().string())) {
        std::fprintf(stderr, "compose: %s has no deployment file (remove it)\n",
                     e.path().string().c_str());
        ok = false;
      }
    }
  }
  if (a.check && !ok) {
    std::fprintf(stderr, "compose: regenerate with `hasel compose --all`\n");
    return 1;
  }
  if (a.check) std::printf("compose: %zu deployment(s) up to date\n", names.size());
  return ok ? 0 : 1;
}

}  // namespace

void register_compose(CLI::App& app) {
  auto a = std::make_shared<ComposeArgs>();
  auto* sub = app.add_subcommand("compose",
                                 "write the docker-compose file (+ Cyclone XML) of a deployment; "
                                 "default into deploy/compose/<name>/");
  sub->add_option("deployment", a->deployments, "deployment name(s) or file(s)");
  sub->add_flag("--all", a->all, "every deploy/deployments/*.json");
  sub->add_flag("--check", a->check,
                "write nothing; exit 1 if a committed file is stale or missing");
  sub->add_option("-o,--output", a->output,
                  "compose file to write ('-' = stdout); cyclonedds.xml goes beside it");
  sub->add_option("--root", a->root,
                  "data root holding deploy/ ($HASEL_DATA_DIR, else beside hasel)")
      ->capture_default_str();
  sub->callback([a] {
    const int rc = run_compose(*a);
    if (rc != 0) {
      std::fflush(stdout);
      std::exit(rc);
    }
  });
}

}  // namespace hasel::cli
