// The installed tree is relocatable and the `hasel` command line behaves as documented
// (docs/deployment.md "Installing"): data found beside the executable or in $HASEL_DATA_DIR,
// --version from git describe, every default in --help, usage errors exit 2.
#include <gtest/gtest.h>
#include <sys/wait.h>
#include <unistd.h>

#include <array>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <string>

namespace {

namespace fs = std::filesystem;

struct Result {
  int status = -1;
  std::string out;  // stdout and stderr
};

/// Runs `cmd` through the shell, stdout + stderr captured.
Result run(const std::string& cmd) {
  Result r;
  FILE* p = ::popen((cmd + " 2>&1").c_str(), "r");
  if (!p) return r;
  std::array<char, 4096> buf{};
  while (const std::size_t n = std::fread(buf.data(), 1, buf.size(), p))
    r.out.append(buf.data(), n);
  const int st = ::pclose(p);
  r.status = WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
  return r;
}

std::string q(const fs::path& p) { return "'" + p.string() + "'"; }

std::string slurp(const fs::path& p) {
  std::ifstream in(p);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

/// A fresh temporary folder, removed at the end.
struct TempDir {
  fs::path path;
  TempDir() {
    std::string t = (fs::temp_directory_path() / "hasel_install_XXXXXX").string();
    path = ::mkdtemp(t.data());
  }
  ~TempDir() {
    std::error_code ec;
    fs::remove_all(path, ec);
  }
};

const std::string kHasel = HASEL_CLI_EXE;

TEST(InstalledTree, RunsTheRigFromItsOwnFilesAfterBeingMoved) {
  const TempDir tmp;
  const fs::path first = tmp.path / "first";
  const fs::path moved = tmp.path / "moved";
  const Result inst = run(std::string(HASEL_CMAKE_COMMAND) + " --install " + q(HASEL_BINARY_DIR) +
                          " --prefix " + q(first));
  ASSERT_EQ(inst.status, 0) << inst.out;
  for (const char* f :
       {"bin/hasel", "libexec/hasel-rig/plant_simulator", "libexec/hasel-rig/recorder",
        "share/hasel-rig/deploy/services/rig_lockstep.json", "share/doc/hasel-rig/README.md"})
    EXPECT_TRUE(fs::exists(first / f)) << f;
  // Moved: the first prefix no longer exists, so nothing can be read from it (or the build).
  fs::rename(first, moved);
  const fs::path elsewhere = tmp.path / "elsewhere";
  fs::create_directories(elsewhere);
  const Result rig =
      run("cd " + q(elsewhere) + " && env -u HASEL_DATA_DIR " + q(moved / "bin" / "hasel") +
          " rig --duration 1 --domain 220 --progress 0 --run-dir out --name moved");
  ASSERT_EQ(rig.status, 0) << rig.out;
  const fs::path out = elsewhere / "out";
  EXPECT_TRUE(fs::exists(out / "moved.csv")) << rig.out;
  const auto cfg = nlohmann::json::parse(slurp(out / "moved.rig.json"));
  const std::string data = (moved / "share" / "hasel-rig" / "deploy").string();
  EXPECT_EQ(cfg.at("scenario").get<std::string>().rfind(data, 0), 0u) << cfg.at("scenario");
  EXPECT_EQ(cfg.at("controller_file").get<std::string>().rfind(data, 0), 0u)
      << cfg.at("controller_file");
  // The services that ran are the moved tree's.
  EXPECT_NE(rig.out.find("exported"), std::string::npos) << rig.out;
}

TEST(HaselCli, DataDirFromTheEnvironmentIsTheDefaultConfigFolder) {
  const TempDir tmp;
  const Result r = run("HASEL_DATA_DIR=" + q(tmp.path) + " " + kHasel + " rig --help");
  EXPECT_EQ(r.status, 0) << r.out;
  EXPECT_NE(r.out.find((tmp.path / "deploy" / "services" / "rig_lockstep.json").string()),
            std::string::npos)
      << r.out;
}

TEST(HaselCli, BuildTreeFindsTheSourceDeployFolderBesideItself) {
  const Result r = run("env -u HASEL_DATA_DIR " + kHasel + " rig --help");
  EXPECT_EQ(r.status, 0) << r.out;
  // The build tree's share/hasel-rig is a link to the source folder; the tool names the source.
  const std::string source =
      fs::canonical(fs::path(HASEL_BINARY_DIR) / "share" / "hasel-rig").string();
  EXPECT_NE(r.out.find(source + "/deploy/services/rig_lockstep.json"), std::string::npos) << r.out;
}

TEST(HaselCli, VersionIsTheGitDescribeOfTheSource) {
  const Result v = run(kHasel + " --version");
  ASSERT_EQ(v.status, 0) << v.out;
  ASSERT_FALSE(v.out.empty());
  const Result g = run("git -C " + q(HASEL_SOURCE_DIR) + " describe --tags --always");
  if (g.status != 0) {  // not a git checkout: the fallback names the project version
    EXPECT_NE(v.out.find("-nogit"), std::string::npos) << v.out;
    return;
  }
  std::string want = g.out.substr(0, g.out.find('\n'));
  EXPECT_EQ(v.out.rfind(want, 0), 0u) << "hasel --version: " << v.out << "git: " << want;
}

TEST(HaselCli, UsageErrorsExitTwoAndHelpExitsZero) {
  const Result none = run(kHasel);
  EXPECT_EQ(none.status, 2) << none.out;
  EXPECT_NE(none.out.find("subcommand"), std::string::npos) << none.out;
  const Result unknown = run(kHasel + " no-such-command");
  EXPECT_EQ(unknown.status, 2) << unknown.out;
  const Result bad_opt = run(kHasel + " rig --no-such-option");
  EXPECT_EQ(bad_opt.status, 2) << bad_opt.out;
  const Result bad_val = run(kHasel + " rig --domain 999");
  EXPECT_EQ(bad_val.status, 2) << bad_val.out;
  const Result help = run(kHasel + " --help");
  EXPECT_EQ(help.status, 0) << help.out;
  EXPECT_NE(help.out.find("Exit status"), std::string::npos) << help.out;
}

TEST(HaselCli, FailedCommandExitsOne) {
  const TempDir tmp;
  const fs::path bad = tmp.path / "bad.json";
  std::ofstream(bad) << "not json";
  const Result r = run(kHasel + " rig --config " + q(bad) + " --out-dir " + q(tmp.path / "o"));
  EXPECT_EQ(r.status, 1) << r.out;
  EXPECT_NE(r.out.find("bad.json"), std::string::npos) << r.out;
}

}  // namespace
