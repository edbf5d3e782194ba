#include "hasel/deploy/data_dir.hpp"

#include <cstdlib>
#include <filesystem>
#include <system_error>

namespace hasel::deploy {

namespace fs = std::filesystem;

std::string self_dir() {
  std::error_code ec;
  const fs::path self = fs::read_symlink("/proc/self/exe", ec);
  if (ec) return "";
  return self.parent_path().string();
}

std::string data_dir() {
  if (const char* env = std::getenv("HASEL_DATA_DIR"); env && *env)
    return fs::path(env).lexically_normal().string();
  const fs::path self = self_dir();
  const fs::path installed = (self / ".." / "share" / kInstallName).lexically_normal();
  const fs::path build = (self / ".." / ".." / "share" / kInstallName).lexically_normal();
  std::error_code ec;
  for (const fs::path& d : {installed, build}) {
    // canonical: in the build tree share/hasel-rig is a link to the source folder, and
    // paths derived from it (compose build contexts, relative paths) must name the source.
    if (fs::is_directory(d / "deploy", ec)) {
      const fs::path real = fs::canonical(d, ec);
      return ec ? d.string() : real.string();
    }
  }
  return installed.string();
}

std::string deploy_path(const std::string& rel) {
  return (fs::path(data_dir()) / "deploy" / rel).lexically_normal().string();
}

std::string services_dir_beside_self() {
  const std::string self = self_dir();
  if (self.empty()) return "";
  const fs::path installed = (fs::path(self) / ".." / "libexec" / kInstallName).lexically_normal();
  std::error_code ec;
  if (fs::is_directory(installed, ec)) return installed.string();
  return (fs::path(self) / ".." / ".." / "services").lexically_normal().string();
}

}  // namespace hasel::deploy
