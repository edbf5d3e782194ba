#include "run_dir.hpp"

#include <ctime>
#include <filesystem>
#include <stdexcept>
#include <system_error>

namespace hasel::cli {

namespace fs = std::filesystem;

std::string new_run_dir(const std::string& parent, const std::string& name) {
  const fs::path base = fs::absolute(parent).lexically_normal();
  std::error_code ec;
  fs::create_directories(base, ec);
  if (ec)
    throw std::runtime_error(base.string() + ": cannot create the results folder: " + ec.message());
  const std::time_t now = std::time(nullptr);
  std::tm tm{};
  localtime_r(&now, &tm);
  char stamp[32];
  std::strftime(stamp, sizeof stamp, "%Y%m%d-%H%M%S", &tm);
  fs::path dir;
  for (int k = 1;; ++k) {
    const std::string leaf = name + "-" + stamp + (k == 1 ? "" : "-" + std::to_string(k));
    dir = base / leaf;
    if (fs::create_directory(dir, ec)) break;  // false: exists already (another run this second)
    if (ec)
      throw std::runtime_error(dir.string() + ": cannot create the run folder: " + ec.message());
    if (k > 100) throw std::runtime_error(dir.string() + ": too many runs in one second");
  }
  const fs::path link = base / "latest", tmp = base / (".latest-" + dir.filename().string());
  fs::remove(tmp, ec);
  fs::create_directory_symlink(dir.filename(), tmp, ec);
  if (!ec) fs::rename(tmp, link, ec);  // atomic replacement of the old link
  if (ec)
    throw std::runtime_error(link.string() + ": cannot point the latest link at " + dir.string() +
                             ": " + ec.message());
  return dir.string();
}

bool remove_iio_tree(const std::string& root) {
  const std::string prefix = "/dev/shm/hasel-iio-";
  const std::string p = fs::path(root).lexically_normal().string();
  if (p.rfind(prefix, 0) != 0 || p.size() == prefix.size() || p.find("/..") != std::string::npos)
    return false;
  std::error_code ec;
  return fs::remove_all(p, ec) > 0;
}

}  // namespace hasel::cli
