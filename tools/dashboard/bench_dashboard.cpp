// bench_dashboard: the dashboard's CPU overhead on a lockstep rig, in one invocation.
//
// Runs `hasel rig` (lockstep, --duration D) --pairs times in each of three ways, the order
// rotating from one round to the next: without a dashboard ("off"); with `hasel dashboard`
// reading the recorder's decimated Observation topic ("observation", the default); with
// `hasel dashboard --raw-topics` subscribed to the 1 kHz rig topics themselves ("raw").
// With a dashboard, an SSE client in this process reads /api/events the whole time (as an
// open browser tab does). CPU time = user + system of the `hasel rig` process tree (wait4: the
// rig reaps its six children, the recorder that publishes the Observations among them) and of
// the dashboard process, over its whole life (start-up, discovery and the idle tail included)
// and over the rig's run only (/proc/<pid>/stat before and after). Prints per round and the
// medians, per dashboard mode:
//   overhead = (rig CPU with + dashboard CPU) / rig CPU without - 1
//   dashboard share = dashboard CPU / rig CPU with (whole life; and during the run)
//   wall ratio = rig wall with / rig wall without
//   fresh updates/s = events that brought new trace points, per second from the first such
//                     event to the last (the rig's start-up and export carry no samples)
// and, to see which of the rig's processes pays for the dashboard's readers, the median CPU of
// each process of the rig's tree per mode (/proc/<pid>/stat every 100 ms, by executable; what
// the sampling misses, exit tails and processes shorter than 100 ms, as one remainder row).
// --skip-raw leaves out the raw-topics runs.
//
//   bench_dashboard --hasel build/tools/hasel/hasel [--duration 3] [--pairs 3] [--domain 229]
//                   [--skip-raw]
#include <httplib.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/resource.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <regex>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "hasel/deploy/process.hpp"

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

namespace {

struct Proc {
  pid_t pid = -1;
  std::string log;
};

Proc spawn(const std::string& exe, const std::vector<std::string>& args, const std::string& log) {
  Proc p;
  p.log = log;
  p.pid = fork();
  if (p.pid == 0) {
    prctl(PR_SET_PDEATHSIG, SIGKILL);
    FILE* f = fopen(log.c_str(), "w");
    if (f) {
      dup2(fileno(f), 1);
      dup2(fileno(f), 2);
    }
    std::vector<char*> argv{const_cast<char*>(exe.c_str())};
    for (const auto& a : args) argv.push_back(const_cast<char*>(a.c_str()));
    argv.push_back(nullptr);
    execv(exe.c_str(), argv.data());
    _exit(127);
  }
  return p;
}

struct Done {
  int status;
  double cpu_s;
};

Done reap(const Proc& p) {
  int st = 0;
  struct rusage ru {};
  if (wait4(p.pid, &st, 0, &ru) != p.pid) throw std::runtime_error("wait4 failed");
  const double cpu = static_cast<double>(ru.ru_utime.tv_sec + ru.ru_stime.tv_sec) +
                     1e-6 * static_cast<double>(ru.ru_utime.tv_usec + ru.ru_stime.tv_usec);
  return {WIFEXITED(st) ? WEXITSTATUS(st) : 128 + WTERMSIG(st), cpu};
}

std::string slurp(const std::string& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

double median(std::vector<double> v) {
  if (v.empty()) return std::numeric_limits<double>::quiet_NaN();
  std::sort(v.begin(), v.end());
  return v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
}

// CPU (user + system) a live process has used so far.
double live_cpu_s(pid_t pid) {
  const std::optional<double> cpu = hasel::deploy::process_cpu_s(pid);
  if (!cpu) throw std::runtime_error("cannot read /proc/" + std::to_string(pid) + "/stat");
  return *cpu;
}

// What a live process runs, from /proc/<pid>/cmdline: the executable's file name, with the
// subcommand for hasel ("hasel rig"); "" once it is gone.
std::string name_of(pid_t pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/cmdline");
  std::string exe, sub;
  std::getline(in, exe, '\0');
  std::getline(in, sub, '\0');
  if (exe.empty()) return "";
  std::string name = fs::path(exe).filename().string();
  if (name == "hasel" && !sub.empty()) name += " " + sub;
  return name;
}

// The live descendants of `pid` (the children of each of its threads, recursively).
void descendants(pid_t pid, std::vector<pid_t>& out) {
  std::error_code ec;
  for (const auto& task : fs::directory_iterator("/proc/" + std::to_string(pid) + "/task", ec)) {
    std::ifstream in(task.path() / "children");
    for (pid_t c; in >> c;) {
      out.push_back(c);
      descendants(c, out);
    }
  }
}

// Per-process CPU of a process tree, sampled every `period` while it runs: the last value
// read of each process, by what it runs (the rig's services: recorder, controller, ...; the
// rig's own process as "hasel rig"). A process's CPU after its last sample (its exit) and the
// processes that lived less than one period are not seen: the caller reports the remainder.
class TreeSampler {
 public:
  TreeSampler(pid_t root, std::chrono::milliseconds period)
      : thread_([this, root, period] {
          while (!stop_.load()) {
            sample(root);
            std::this_thread::sleep_for(period);
          }
        }) {}
  ~TreeSampler() { finish(); }
  void finish() {
    stop_ = true;
    if (thread_.joinable()) thread_.join();
  }
  // CPU seconds by command name (after finish()).
  std::map<std::string, double> by_name() const {
    std::map<std::string, double> out;
    for (const auto& [pid, pc] : last_) out[pc.first] += pc.second;
    return out;
  }

 private:
  void sample(pid_t root) {
    std::vector<pid_t> pids{root};
    descendants(root, pids);
    for (pid_t p : pids) {
      const std::string name = name_of(p);
      if (name.empty()) continue;
      try {
        const double cpu = live_cpu_s(p);
        auto& slot = last_[p];
        slot.first = name;  // the latest: a forked child runs its own executable once it exec'd
        slot.second = std::max(slot.second, cpu);
      } catch (const std::exception&) {
        // Exited between listing and reading.
      }
    }
  }

  std::atomic<bool> stop_{false};
  std::map<pid_t, std::pair<std::string, double>> last_;  // pid -> (name, CPU s)
  std::thread thread_;
};

enum class Mode { kOff, kObservation, kRaw };

struct RigRun {
  double cpu_s = 0, wall_s = 0, dash_cpu_s = 0;
  double dash_cpu_during_s =
      0;  // the dashboard's CPU while the rig ran (no start-up, no idle tail)
  long events = 0;
  long fresh_during = 0;    // events with new trace points while the rig ran
  double fresh_span_s = 0;  // from the first of them to the last
  bool health_failed = false;
  std::map<std::string, double> per_process;  // sampled CPU s by what the process runs
  double fresh_hz() const {
    return fresh_during > 1 && fresh_span_s > 0
               ? static_cast<double>(fresh_during - 1) / fresh_span_s
               : 0.0;
  }
};

RigRun run_rig(const std::string& hasel, const fs::path& dir, const std::string& domain,
               const std::string& tag, double duration, Mode mode) {
  const bool with_dashboard = mode != Mode::kOff;
  Proc dash;
  std::atomic<bool> stop_client{false}, rig_running{false};
  std::atomic<long> events{0}, fresh{0};
  Clock::time_point first_fresh{}, last_fresh{};  // written by the client thread only
  std::thread client;
  if (with_dashboard) {
    fs::remove(dir / "dashboard.log");  // else the previous run's URL is read before the new one
    std::vector<std::string> args = {"dashboard", "--domain", domain, "--tag", tag, "--port", "0"};
    if (mode == Mode::kRaw) args.push_back("--raw-topics");
    dash = spawn(hasel, args, (dir / "dashboard.log").string());
    const std::regex url(R"(http://127\.0\.0\.1:(\d+)/)");
    std::smatch m;
    const auto t0 = Clock::now();
    std::string out;
    while (!std::regex_search(out = slurp(dash.log), m, url)) {
      if (Clock::now() - t0 > std::chrono::seconds(30))
        throw std::runtime_error("dashboard did not start: " + out);
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
    const int port = std::stoi(m[1]);
    client = std::thread([port, &stop_client, &events, &fresh, &rig_running, &first_fresh,
                          &last_fresh] {
      httplib::Client cli("127.0.0.1", port);
      cli.set_read_timeout(5, 0);
      std::string buf;
      cli.Get("/api/events", [&](const char* data, size_t n) {
        buf.append(data, n);
        for (auto end = buf.find("\n\n"); end != std::string::npos; end = buf.find("\n\n")) {
          ++events;
          // New trace points: a non-empty "points" array in the event.
          if (rig_running.load() && buf.substr(0, end).find("\"points\":[[") != std::string::npos) {
            last_fresh = Clock::now();
            if (fresh++ == 0) first_fresh = last_fresh;
          }
          buf.erase(0, end + 2);
        }
        return !stop_client.load();
      });
    });
  }
  const double dash_before = with_dashboard ? live_cpu_s(dash.pid) : 0.0;
  rig_running = true;
  const auto t0 = Clock::now();
  const Proc rig =
      spawn(hasel,
            {"rig", "--domain", domain, "--tag", tag, "--duration", std::to_string(duration),
             "--run-dir", dir.string(), "--name", "bench", "--progress", "0", "--overwrite"},
            (dir / "rig.log").string());
  TreeSampler sampler(rig.pid, std::chrono::milliseconds(100));
  const Done r = reap(rig);
  sampler.finish();
  rig_running = false;
  RigRun out;
  out.cpu_s = r.cpu_s;
  out.wall_s = std::chrono::duration<double>(Clock::now() - t0).count();
  out.per_process = sampler.by_name();
  double seen = 0;
  for (const auto& [name, cpu] : out.per_process) seen += cpu;
  out.per_process["(exit tails, short-lived)"] = r.cpu_s - seen;
  if (with_dashboard) {
    out.dash_cpu_during_s = live_cpu_s(dash.pid) - dash_before;
    stop_client = true;
    kill(dash.pid, SIGTERM);
    const Done d = reap(dash);
    client.join();
    out.dash_cpu_s = d.cpu_s;
    out.events = events.load();
    out.fresh_during = fresh.load();  // the client thread has been joined
    out.fresh_span_s = std::chrono::duration<double>(last_fresh - first_fresh).count();
    if (out.events == 0)
      throw std::runtime_error("the event-stream client received nothing: no measurement");
  }
  // Exit status 4: the run completed and its health verdict failed (on a loaded machine, the
  // recorder's losses): its CPU figures stand, and the run is marked. Anything else is fatal.
  out.health_failed = r.status == 4;
  if (r.status != 0 && r.status != 4)
    throw std::runtime_error("hasel rig failed:\n" + slurp((dir / "rig.log").string()));
  return out;
}

}  // namespace

int main(int argc, char** argv) {
  std::string hasel;
  double duration = 3;
  int pairs = 3;
  std::string domain = "229";
  bool skip_raw = false;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    const auto next = [&]() -> std::string {
      if (i + 1 >= argc) throw std::invalid_argument(a + " needs a value");
      return argv[++i];
    };
    if (a == "--hasel")
      hasel = next();
    else if (a == "--duration")
      duration = std::stod(next());
    else if (a == "--pairs")
      pairs = std::stoi(next());
    else if (a == "--domain")
      domain = next();
    else if (a == "--skip-raw")
      skip_raw = true;
    else {
      std::fprintf(stderr, "bench_dashboard: unknown option %s\n", a.c_str());
      return 2;
    }
  }
  if (hasel.empty()) {
    std::fprintf(stderr,
                 "usage: bench_dashboard --hasel PATH [--duration S] [--pairs N] [--domain ID] "
                 "[--skip-raw]\n");
    return 2;
  }
  const fs::path dir =
      fs::temp_directory_path() / ("hasel_bench_dashboard-" + std::to_string(getpid()));
  fs::create_directories(dir);
  const std::string tag = "bench-dash-" + std::to_string(getpid());
  struct Series {
    std::vector<double> overhead, share, share_during, wall, fresh_hz;
  };
  Series obs, raw;
  // Per mode, per process: the sampled CPU of each round.
  std::map<Mode, std::map<std::string, std::vector<double>>> procs;
  const auto load = [] {
    double l[3] = {0, 0, 0};
    if (getloadavg(l, 3) != 3) return std::string("?");
    char b[64];
    std::snprintf(b, sizeof b, "%.2f %.2f %.2f", l[0], l[1], l[2]);
    return std::string(b);
  };
  std::printf(
      "bench_dashboard: lockstep rig, %.1f s of the Fig. 8 scenario, %d rounds of off / "
      "observation%s; load average %s\n",
      duration, pairs, skip_raw ? "" : " / raw", load().c_str());
  std::printf("%5s %-12s %12s %12s %12s %9s %8s %9s\n", "round", "dashboard", "rig CPU", "dash CPU",
              "dash in run", "wall", "events", "fresh/s");
  try {
    for (int p = 0; p < pairs; ++p) {
      std::vector<Mode> order = {Mode::kOff, Mode::kObservation};
      if (!skip_raw) order.push_back(Mode::kRaw);
      std::rotate(order.begin(), order.begin() + p % static_cast<int>(order.size()), order.end());
      std::map<Mode, RigRun> runs;
      for (Mode m : order) runs[m] = run_rig(hasel, dir, domain, tag, duration, m);
      const RigRun& off = runs[Mode::kOff];
      for (Mode m : {Mode::kOff, Mode::kObservation, Mode::kRaw}) {
        if (runs.count(m) == 0) continue;
        const RigRun& r = runs[m];
        for (const auto& [name, cpu] : r.per_process) procs[m][name].push_back(cpu);
        const char* name = m == Mode::kOff           ? "off"
                           : m == Mode::kObservation ? "observation"
                                                     : "raw";
        std::printf("%5d %-12s %11.3fs %11.3fs %11.3fs %8.2fs %8ld %9.1f  %s\n", p, name, r.cpu_s,
                    r.dash_cpu_s, r.dash_cpu_during_s, r.wall_s, r.events, r.fresh_hz(),
                    r.health_failed ? "FAIL (exit 4)" : "pass");
        std::fflush(stdout);
        if (m == Mode::kOff) continue;
        Series& s = m == Mode::kObservation ? obs : raw;
        s.overhead.push_back((r.cpu_s + r.dash_cpu_s) / off.cpu_s - 1);
        s.share.push_back(r.dash_cpu_s / r.cpu_s);
        s.share_during.push_back(r.dash_cpu_during_s / r.cpu_s);
        s.wall.push_back(r.wall_s / off.wall_s);
        s.fresh_hz.push_back(r.fresh_hz());
      }
    }
  } catch (const std::exception& e) {
    std::fprintf(stderr, "bench_dashboard: %s\n", e.what());
    return 1;
  }
  fs::remove_all(dir);
  // Per process of the rig: where the rig's extra CPU with a dashboard goes.
  std::printf("\nper process of the rig, median CPU [s] (sampled every 100 ms)\n%-28s %9s %12s %8s",
              "process", "off", "observation", "change");
  if (!skip_raw) std::printf(" %12s %8s", "raw topics", "change");
  std::printf("\n");
  const auto med_of = [&](Mode m, const std::string& name) {
    auto it = procs[m].find(name);
    return it == procs[m].end() ? 0.0 : median(it->second);
  };
  for (const auto& [name, v] : procs[Mode::kOff]) {
    const double off = median(v), o = med_of(Mode::kObservation, name);
    std::printf("%-28s %8.3fs %11.3fs %+7.1f%%", name.c_str(), off, o,
                off > 0 ? 100 * (o / off - 1) : 0.0);
    if (!skip_raw) {
      const double r = med_of(Mode::kRaw, name);
      std::printf(" %11.3fs %+7.1f%%", r, off > 0 ? 100 * (r / off - 1) : 0.0);
    }
    std::printf("\n");
  }
  std::printf("\nload average at the end %s\n", load().c_str());
  std::printf("%-56s %12s %12s\n", "median over the rounds", "observation", "raw topics");
  const auto row = [](const char* what, const std::vector<double>& a, const std::vector<double>& b,
                      double scale, const char* unit) {
    std::printf("%-56s %10.1f%s %10.1f%s\n", what, scale * median(a), unit, scale * median(b),
                unit);
  };
  row("CPU overhead (rig on + dashboard) / rig off - 1", obs.overhead, raw.overhead, 100, " %");
  row("dashboard CPU / rig CPU", obs.share, raw.share, 100, " %");
  row("dashboard CPU during the run / rig CPU", obs.share_during, raw.share_during, 100, " %");
  std::printf("%-56s %12.3f %12.3f\n", "wall time ratio on / off", median(obs.wall),
              median(raw.wall));
  row("page updates with new trace points per second", obs.fresh_hz, raw.fresh_hz, 1, "  ");
  return 0;
}
