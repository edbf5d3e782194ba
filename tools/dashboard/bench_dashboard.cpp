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
//
//   bench_dashboard --hasel build/tools/hasel/hasel [--duration 3] [--pairs 3] [--domain 229]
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
#include <map>
#include <regex>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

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
  std::sort(v.begin(), v.end());
  return v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
}

// CPU (user + system) a live process has used so far, from /proc/<pid>/stat (fields 14, 15).
double live_cpu_s(pid_t pid) {
  std::ifstream in("/proc/" + std::to_string(pid) + "/stat");
  std::string line;
  std::getline(in, line);
  const auto close = line.rfind(')');  // the command name may hold spaces
  if (close == std::string::npos)
    throw std::runtime_error("cannot read /proc/" + std::to_string(pid) + "/stat");
  std::istringstream rest(line.substr(close + 2));
  std::string field;
  unsigned long long utime = 0, stime = 0;
  for (int k = 3; k <= 15 && rest >> field; ++k) {
    if (k == 14) utime = std::stoull(field);
    if (k == 15) stime = std::stoull(field);
  }
  return static_cast<double>(utime + stime) / static_cast<double>(sysconf(_SC_CLK_TCK));
}

enum class Mode { kOff, kObservation, kRaw };

struct RigRun {
  double cpu_s, wall_s, dash_cpu_s = 0;
  double dash_cpu_during_s =
      0;  // the dashboard's CPU while the rig ran (no start-up, no idle tail)
  long events = 0;
  long fresh_during = 0;    // events with new trace points while the rig ran
  double fresh_span_s = 0;  // from the first of them to the last
  bool health_failed = false;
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
  const Done r = reap(rig);
  rig_running = false;
  RigRun out{r.cpu_s, std::chrono::duration<double>(Clock::now() - t0).count()};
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
    else {
      std::fprintf(stderr, "bench_dashboard: unknown option %s\n", a.c_str());
      return 2;
    }
  }
  if (hasel.empty()) {
    std::fprintf(stderr,
                 "usage: bench_dashboard --hasel PATH [--duration S] [--pairs N] [--domain ID]\n");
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
  std::printf(
      "bench_dashboard: lockstep rig, %.1f s of the Fig. 8 scenario, %d rounds of off / "
      "observation / raw\n",
      duration, pairs);
  std::printf("%5s %-12s %12s %12s %12s %9s %8s %9s\n", "round", "dashboard", "rig CPU", "dash CPU",
              "dash in run", "wall", "events", "fresh/s");
  try {
    for (int p = 0; p < pairs; ++p) {
      std::vector<Mode> order = {Mode::kOff, Mode::kObservation, Mode::kRaw};
      std::rotate(order.begin(), order.begin() + p % 3, order.end());
      std::map<Mode, RigRun> runs;
      for (Mode m : order) runs[m] = run_rig(hasel, dir, domain, tag, duration, m);
      const RigRun& off = runs[Mode::kOff];
      for (Mode m : {Mode::kOff, Mode::kObservation, Mode::kRaw}) {
        const RigRun& r = runs[m];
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
