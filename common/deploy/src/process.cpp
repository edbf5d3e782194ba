#include "hasel/deploy/process.hpp"

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <atomic>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>
#include <thread>

extern char** environ;

namespace hasel::deploy {
namespace {

using Clock = std::chrono::steady_clock;

void write_all(int fd, const char* s, std::size_t n) {
  while (n > 0) {
    const ssize_t w = ::write(fd, s, n);
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) return;
    s += w;
    n -= static_cast<std::size_t>(w);
  }
}

const char* signal_name(int sig) {
  switch (sig) {
    case SIGINT:
      return "SIGINT";
    case SIGTERM:
      return "SIGTERM";
    case SIGKILL:
      return "SIGKILL";
    case SIGSEGV:
      return "SIGSEGV";
    case SIGABRT:
      return "SIGABRT";
    case SIGBUS:
      return "SIGBUS";
    case SIGFPE:
      return "SIGFPE";
    case SIGPIPE:
      return "SIGPIPE";
    case SIGHUP:
      return "SIGHUP";
    default:
      return nullptr;
  }
}

std::atomic<int> g_first_signal{0};
std::atomic<int> g_signal_count{0};
struct sigaction g_old_int {
}, g_old_term{};
extern "C" void on_stop_signal(int sig) {
  int expected = 0;
  g_first_signal.compare_exchange_strong(expected, sig);
  g_signal_count.fetch_add(1);
}

}  // namespace

std::string find_executable(const std::string& program, const std::string& bin_dir,
                            bool search_path) {
  namespace fs = std::filesystem;
  const auto ok = [](const fs::path& p) {
    std::error_code ec;
    return fs::is_regular_file(p, ec) && ::access(p.c_str(), X_OK) == 0;
  };
  if (!bin_dir.empty()) {
    if (ok(fs::path(bin_dir) / program / program))
      return (fs::path(bin_dir) / program / program).string();
    if (ok(fs::path(bin_dir) / program)) return (fs::path(bin_dir) / program).string();
  }
  if (!search_path) return "";
  const char* path = std::getenv("PATH");
  for (std::string rest = path ? path : ""; !rest.empty();) {
    const auto c = rest.find(':');
    const std::string dir = rest.substr(0, c);
    rest = c == std::string::npos ? "" : rest.substr(c + 1);
    if (!dir.empty() && ok(fs::path(dir) / program)) return (fs::path(dir) / program).string();
  }
  return "";
}

std::string describe_status(int status) {
  if (status > 128 && status < 128 + 65) {
    const char* n = signal_name(status - 128);
    return "killed by signal " + std::to_string(status - 128) +
           (n ? std::string(" (") + n + ")" : "");
  }
  return "status " + std::to_string(status);
}

std::string describe_exit(const std::string& name, int status) {
  return name + (status > 128 && status < 128 + 65 ? " was " : " exited with ") +
         describe_status(status);
}

ChildProcess::ChildProcess(const ProcessSpec& spec)
    : name_(spec.name), log_(spec.log_file), stop_grace_s_(spec.stop_grace_s) {
  // Everything the child needs is built before fork (no allocation in the child).
  std::vector<std::string> env_store;
  for (char** e = environ; e && *e; ++e) {
    const char* eq = std::strchr(*e, '=');
    const std::string key =
        eq ? std::string(*e, static_cast<std::size_t>(eq - *e)) : std::string(*e);
    if (!spec.env.count(key)) env_store.emplace_back(*e);
  }
  for (const auto& [k, v] : spec.env) env_store.push_back(k + "=" + v);
  std::vector<char*> envp;
  for (auto& s : env_store) envp.push_back(s.data());
  envp.push_back(nullptr);
  std::vector<std::string> argv_store{spec.exe};
  argv_store.insert(argv_store.end(), spec.args.begin(), spec.args.end());
  std::vector<char*> argv;
  for (auto& s : argv_store) argv.push_back(s.data());
  argv.push_back(nullptr);
  const std::string exec_failed = "exec " + spec.exe + " failed: ";
  const std::string cd_failed = "cannot change to the working directory " + spec.cwd + "\n";

  int fds[2] = {-1, -1};
  if (spec.capture && ::pipe2(fds, O_CLOEXEC) != 0)
    throw std::runtime_error("pipe failed for " + name_ + ": " + std::strerror(errno));
  const pid_t parent = ::getpid();
  pid_ = ::fork();
  if (pid_ < 0) {
    if (spec.capture) {
      ::close(fds[0]);
      ::close(fds[1]);
    }
    throw std::runtime_error("fork failed for " + name_ + ": " + std::strerror(errno));
  }
  if (pid_ == 0) {
    ::setpgid(0, 0);
    ::prctl(PR_SET_PDEATHSIG, SIGKILL);
    if (::getppid() != parent) ::_exit(1);  // the launcher died before prctl
    ::signal(SIGINT, SIG_DFL);
    ::signal(SIGTERM, SIG_DFL);
    ::signal(SIGPIPE, SIG_DFL);
    sigset_t none;
    sigemptyset(&none);
    ::sigprocmask(SIG_SETMASK, &none, nullptr);
    const int in = ::open("/dev/null", O_RDONLY);
    if (in >= 0) ::dup2(in, 0);
    int out = -1;
    if (spec.capture) {
      out = fds[1];
    } else if (!spec.log_file.empty()) {
      out = ::open(spec.log_file.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
    }
    if (out >= 0) {
      ::dup2(out, 1);
      ::dup2(out, 2);
    }
    if (!spec.cwd.empty() && ::chdir(spec.cwd.c_str()) != 0) {
      write_all(2, cd_failed.data(), cd_failed.size());
      ::_exit(127);
    }
    ::execve(argv[0], argv.data(), envp.data());
    const char* why = std::strerror(errno);
    write_all(2, exec_failed.data(), exec_failed.size());
    write_all(2, why, std::strlen(why));
    write_all(2, "\n", 1);
    ::_exit(127);
  }
  if (spec.capture) {
    ::close(fds[1]);
    out_fd_ = fds[0];
    ::fcntl(out_fd_, F_SETFL, ::fcntl(out_fd_, F_GETFL) | O_NONBLOCK);
  }
}

namespace {
ProcessSpec logged_spec(const std::string& exe, const std::vector<std::string>& args,
                        const std::string& log_file, double stop_grace_s) {
  ProcessSpec spec;
  spec.name = std::filesystem::path(exe).filename().string();
  spec.exe = exe;
  spec.args = args;
  spec.log_file = log_file;
  spec.stop_grace_s = stop_grace_s;
  return spec;
}
}  // namespace

ChildProcess::ChildProcess(const std::string& exe, const std::vector<std::string>& args,
                           const std::string& log_file, double stop_grace_s)
    : ChildProcess(logged_spec(exe, args, log_file, stop_grace_s)) {}

ChildProcess::~ChildProcess() {
  if (pid_ > 0 && !poll()) stop();
  close_output();
}

void ChildProcess::close_output() {
  if (out_fd_ >= 0) ::close(out_fd_);
  out_fd_ = -1;
}

std::optional<int> ChildProcess::poll() {
  if (status_ || pid_ <= 0) return status_;
  int st = 0;
  const pid_t r = ::waitpid(pid_, &st, WNOHANG);
  if (r == pid_) status_ = WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
  return status_;
}

std::optional<int> ChildProcess::wait(double timeout_s) {
  const auto end = Clock::now() + std::chrono::duration<double>(timeout_s);
  for (;;) {
    if (auto s = poll()) return s;
    if (Clock::now() >= end) return std::nullopt;
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
}

void ChildProcess::signal(int sig) {
  if (pid_ > 0 && !poll()) ::kill(pid_, sig);
}

int ChildProcess::stop() { return stop(SIGTERM, stop_grace_s_); }

int ChildProcess::stop(int first, double grace_s) {
  if (auto s = poll()) return *s;
  ::kill(pid_, first);
  if (auto s = wait(grace_s)) return *s;
  ::kill(pid_, SIGKILL);
  int st = 0;
  while (::waitpid(pid_, &st, 0) < 0 && errno == EINTR) {
  }
  status_ = WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st);
  return *status_;
}

// ------------------------------------------------------------------------------------------

struct OutputPump::Stream {
  ChildProcess* child = nullptr;
  int fd = -1;
  std::string name, buf;
  FILE* log = nullptr;
};

OutputPump::OutputPump() = default;

OutputPump::~OutputPump() {
  for (auto& s : streams_) {
    if (s->log) std::fclose(s->log);
  }
}

void OutputPump::add(ChildProcess& child, const std::string& log_file) {
  auto s = std::make_unique<Stream>();
  s->child = &child;
  s->fd = child.output_fd();
  s->name = child.name();
  if (!log_file.empty()) s->log = std::fopen(log_file.c_str(), "we");  // e: O_CLOEXEC
  width_ = std::max(width_, s->name.size());
  streams_.push_back(std::move(s));
}

void OutputPump::say(const std::string& line) {
  const std::string prefix = "[launch]";
  const std::string out =
      prefix + std::string(width_ + 3 > prefix.size() ? width_ + 3 - prefix.size() : 1, ' ') +
      line + "\n";
  std::fwrite(out.data(), 1, out.size(), stdout);
  std::fflush(stdout);
}

void OutputPump::read_from(Stream& s, bool to_eof) {
  if (s.fd < 0) return;
  char chunk[8192];
  bool eof = false;
  for (;;) {
    const ssize_t n = ::read(s.fd, chunk, sizeof chunk);
    if (n > 0) {
      s.buf.append(chunk, static_cast<std::size_t>(n));
      continue;
    }
    if (n < 0 && errno == EINTR) continue;
    eof = n == 0;
    break;  // EAGAIN: nothing more now
  }
  const std::string prefix = "[" + s.name + "]" + std::string(width_ + 3 - s.name.size() - 2, ' ');
  std::string out;
  std::size_t start = 0;
  for (std::size_t nl; (nl = s.buf.find('\n', start)) != std::string::npos; start = nl + 1) {
    out += prefix;
    out.append(s.buf, start, nl - start + 1);
    if (s.log) std::fwrite(s.buf.data() + start, 1, nl - start + 1, s.log);
  }
  s.buf.erase(0, start);
  if ((eof || to_eof) && !s.buf.empty()) {
    out += prefix + s.buf + "\n";
    if (s.log) std::fprintf(s.log, "%s\n", s.buf.c_str());
    s.buf.clear();
  }
  if (!out.empty()) {
    std::fwrite(out.data(), 1, out.size(), stdout);
    std::fflush(stdout);
  }
  if (s.log) std::fflush(s.log);
  if (eof || to_eof) {
    s.child->close_output();
    s.fd = -1;
  }
}

void OutputPump::pump(int timeout_ms) {
  std::vector<pollfd> fds;
  std::vector<Stream*> who;
  for (auto& s : streams_) {
    if (s->fd >= 0) {
      fds.push_back({s->fd, POLLIN, 0});
      who.push_back(s.get());
    }
  }
  if (fds.empty()) {
    std::this_thread::sleep_for(std::chrono::milliseconds(timeout_ms));
    return;
  }
  const int r = ::poll(fds.data(), fds.size(), timeout_ms);
  if (r <= 0) return;
  for (std::size_t i = 0; i < fds.size(); ++i) {
    if (fds[i].revents & (POLLIN | POLLHUP | POLLERR)) read_from(*who[i], false);
  }
}

void OutputPump::drain(ChildProcess& child) {
  for (auto& s : streams_) {
    if (s->child == &child) read_from(*s, true);
  }
}

// ------------------------------------------------------------------------------------------

StopSignals::StopSignals() {
  g_first_signal = 0;
  g_signal_count = 0;
  struct sigaction sa {};
  sa.sa_handler = on_stop_signal;
  sigemptyset(&sa.sa_mask);
  sigaction(SIGINT, &sa, &g_old_int);
  sigaction(SIGTERM, &sa, &g_old_term);
}

StopSignals::~StopSignals() {
  sigaction(SIGINT, &g_old_int, nullptr);
  sigaction(SIGTERM, &g_old_term, nullptr);
}

int StopSignals::received() const { return g_first_signal.load(); }
int StopSignals::count() const { return g_signal_count.load(); }

std::string read_file(const std::string& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::optional<double> process_cpu_s(pid_t pid) {
  const std::string st = read_file("/proc/" + std::to_string(pid) + "/stat");
  const auto close = st.rfind(')');  // the command name may hold spaces
  if (close == std::string::npos) return std::nullopt;
  std::istringstream in(st.substr(close + 2));
  std::string field;
  unsigned long long utime = 0, stime = 0;
  // Fields 3.. after the name: state is 3, utime 14, stime 15.
  for (int i = 3; i <= 15 && in >> field; ++i) {
    if (i == 14) utime = std::stoull(field);
    if (i == 15) stime = std::stoull(field);
  }
  return static_cast<double>(utime + stime) / static_cast<double>(sysconf(_SC_CLK_TCK));
}

nlohmann::json summary_in_log(const std::string& path, const std::string& kind) {
  const std::string s = read_file(path);
  for (auto p = s.rfind(" summary {"); p != std::string::npos;
       p = p == 0 ? std::string::npos : s.rfind(" summary {", p - 1)) {
    const auto line = s.rfind('\n', p);
    const std::string instance = s.substr(line == std::string::npos ? 0 : line + 1,
                                          p - (line == std::string::npos ? 0 : line + 1));
    if (!kind.empty() && instance != kind && instance.rfind(kind + "-", 0) != 0) continue;
    const auto e = s.find('\n', p);
    auto j = nlohmann::json::parse(
        s.substr(p + 9, e == std::string::npos ? std::string::npos : e - p - 9), nullptr, false);
    if (!j.is_discarded()) return j;  // else a line cut short: an earlier one
  }
  return nullptr;
}

}  // namespace hasel::deploy
