#include <fcntl.h>
#include <sys/vfs.h>
#include <unistd.h>

#include <cerrno>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <fstream>
#include <sstream>

#include "hasel/iio/iio.hpp"

namespace hasel::iio {

namespace {
constexpr long kSysfsMagic = 0x62656572;  // linux/magic.h SYSFS_MAGIC

std::string errno_text() { return std::strerror(errno); }

std::string trimmed(const std::string& s) {
  const auto b = s.find_first_not_of(" \t\r\n");
  if (b == std::string::npos) return "";
  const auto e = s.find_last_not_of(" \t\r\n");
  return s.substr(b, e - b + 1);
}
}  // namespace

std::string read_attr(const fs::path& file) {
  // One read(): sysfs attributes are produced whole by the kernel on each open.
  const int fd = ::open(file.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw IioError(file.string() + ": cannot read: " + errno_text());
  char buf[256];
  std::string out;
  for (;;) {
    const ssize_t n = ::read(fd, buf, sizeof buf);
    if (n < 0) {
      if (errno == EINTR) continue;
      const std::string e = errno_text();
      ::close(fd);
      throw IioError(file.string() + ": cannot read: " + e);
    }
    if (n == 0) break;
    out.append(buf, static_cast<size_t>(n));
    if (out.size() > 4096) break;
  }
  ::close(fd);
  return out;
}

double read_number(const fs::path& file) {
  const std::string s = trimmed(read_attr(file));
  char* end = nullptr;
  errno = 0;
  const double v = std::strtod(s.c_str(), &end);
  if (s.empty() || end != s.c_str() + s.size() || errno == ERANGE || !std::isfinite(v)) {
    throw IioError(file.string() + ": not a number: '" + s + "'");
  }
  return v;
}

int64_t read_integer(const fs::path& file) {
  const std::string s = trimmed(read_attr(file));
  char* end = nullptr;
  errno = 0;
  const long long v = std::strtoll(s.c_str(), &end, 10);
  if (s.empty() || end != s.c_str() + s.size() || errno == ERANGE) {
    throw IioError(file.string() + ": not an integer: '" + s + "'");
  }
  return v;
}

bool on_sysfs(const fs::path& path) {
  struct statfs st {};
  if (::statfs(path.c_str(), &st) != 0) return false;
  return static_cast<long>(st.f_type) == kSysfsMagic;
}

namespace {
void write_all(int fd, const std::string& s, const fs::path& file) {
  size_t done = 0;
  while (done < s.size()) {
    const ssize_t n = ::write(fd, s.data() + done, s.size() - done);
    if (n < 0) {
      if (errno == EINTR) continue;
      throw IioError(file.string() + ": cannot write: " + errno_text());
    }
    done += static_cast<size_t>(n);
  }
}
}  // namespace

void write_attr(const fs::path& file, std::string_view value) {
  const std::string s = std::string(value) + "\n";
  if (on_sysfs(file)) {
    const int fd = ::open(file.c_str(), O_WRONLY | O_CLOEXEC);
    if (fd < 0) throw IioError(file.string() + ": cannot write: " + errno_text());
    try {
      write_all(fd, s, file);
    } catch (...) {
      ::close(fd);
      throw;
    }
    ::close(fd);
    return;
  }
  fs::path tmp = file;
  tmp += ".tmp." + std::to_string(::getpid());
  const int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0)
    throw IioError(file.string() + ": cannot write (temp file " + tmp.string() +
                   "): " + errno_text());
  try {
    write_all(fd, s, file);
  } catch (...) {
    ::close(fd);
    ::unlink(tmp.c_str());
    throw;
  }
  ::close(fd);
  if (::rename(tmp.c_str(), file.c_str()) != 0) {
    const std::string e = errno_text();
    ::unlink(tmp.c_str());
    throw IioError(file.string() + ": cannot replace: " + e);
  }
}

}  // namespace hasel::iio
