// hasel launch <deployment>: starts the processes of a deployment (deploy/deployments/*.json,
// see deploy/README.md) on this machine, exactly as its docker-compose file does (same plan:
// commands, configs, environment; working directory = the source root), and supervises them:
//   - every line a child writes (stdout and stderr) is printed as "[service] line" and kept raw
//     in <run_dir>/logs/<service>.log; the launcher's own lines are "[launch] ...";
//   - services start in the order of their `after`, each once those are ready (`ready_file`);
//   - the run ends normally when an `ends_run` process exits with 0 (the lockstep plant): the
//     `follows_run` ones get end_grace_s to exit by themselves, then `until_stopped` ones
//     (the recorder) are stopped; exit 0. --duration S stops all after S s (exit 0 unless one
//     had to be killed or crashed while stopping);
//   - any unexpected exit (non-zero status, a signal, an `until_stopped` process leaving, or
//     a `follows_run` one leaving without the end of the run following within end_grace_s)
//     stops all the others and fails (exit 1), naming the process and its status;
//   - SIGINT / SIGTERM: forwarded as SIGINT to every child (recorder last), SIGKILL after
//     stop_grace_s (at once on a second Ctrl-C); exit 128 + signal.
// Stopping = SIGINT, then SIGKILL after the grace period. No DDS in this process.
// Each run gets a new folder, <deployment run_dir>-YYYYMMDD-HHMMSS (results/latest -> it), so
// no recording is replaced; --run-dir names the folder exactly (the recorder then refuses an
// existing recording unless --overwrite). Temporary IIO trees (HASEL_IIO_ROOT under
// /dev/shm/hasel-iio-) are removed when the run ends.
#include <signal.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>

#include "commands.hpp"
#include "hasel/deploy/compose.hpp"
#include "hasel/deploy/data_dir.hpp"
#include "hasel/deploy/deployment.hpp"
#include "hasel/deploy/process.hpp"
#include "hasel/service/option_checks.hpp"
#include "launch_verdict.hpp"
#include "run_dir.hpp"

namespace hasel::cli {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using deploy::ExitRole;

struct LaunchArgs {
  std::string deployment;
  std::string only;
  int domain = -1;
  std::string tag;
  bool tag_set = false;
  double duration_s = 0;
  std::string run_dir;
  std::string bin_dir;
  std::string root = deploy::data_dir();
  bool dry_run = false;
  bool dashboard = false;
  bool dashboard_estop = false;
  int dashboard_port = 8642;
  bool overwrite = false;
  bool processes = false;    // ignore the deployment's "containers"
  std::string security_dir;  // hasel security init DIR ("" = $HASEL_SECURITY_DIR, else none)
};

std::string join(const std::vector<std::string>& v) {
  std::string s;
  for (const auto& x : v) s += (s.empty() ? "" : " ") + x;
  return s;
}

class Launcher {
 public:
  Launcher(const deploy::Plan& plan, std::map<std::string, std::string> exes, fs::path run_abs,
           double duration_s)
      : plan_(plan), exes_(std::move(exes)), run_abs_(std::move(run_abs)), duration_s_(duration_s) {
    std::size_t width = 0;
    for (const auto& p : plan_.processes) {
      procs_.push_back(Proc{&p, nullptr});
      has_end_ = has_end_ || p.exit == ExitRole::kEndsRun;
      width = std::max(width, p.name.size());
    }
    out_.set_width(width);
  }

  /// 0 after a normal end, 128 + signal after SIGINT/SIGTERM; throws on a failure.
  int run() {
    say("deployment " + plan_.deployment + " (" + plan_.file + "): " +
        std::to_string(procs_.size()) + " process(es), domain " + std::to_string(plan_.domain_id) +
        (plan_.tag.empty() ? "" : ", tag " + plan_.tag) + ", partition " + plan_.partition +
        ", interface " + plan_.network.interface + "; logs in " + (run_abs_ / "logs").string());
    t0_ = Clock::now();
    for (;;) {
      out_.pump(20);
      reap();
      if (!failure_.empty()) return fail_now();
      if (const int sig = signals_.received()) {
        say(std::string(sig == SIGINT ? "SIGINT" : "SIGTERM") +
            " received: stopping every process");
        stop_all(true);
        return 128 + sig;
      }
      if (plan_.only && procs_[0].done) {
        if (procs_[0].status != 0)
          throw std::runtime_error(deploy::describe_exit(procs_[0].plan->name, procs_[0].status));
        say(procs_[0].plan->name + " exited with status 0");
        return 0;
      }
      if (!ending_ && duration_s_ > 0 && elapsed() >= duration_s_) {
        say("--duration " + num(duration_s_) + " s reached: stopping every process");
        stop_all(false);
        if (!failure_.empty()) return fail_now(false);
        say("run ended after --duration; every process stopped");
        return 0;
      }
      if (ending_) {
        if (const int rc = continue_ending(); rc >= 0) return rc;
        if (!failure_.empty()) return fail_now();
        continue;
      }
      if (early_exit_ && Clock::now() > early_deadline_ && failure_.empty())
        failure_ =
            *early_exit_ +
            " exited (status 0) before the end of the run (nothing ended it within end_grace_s = " +
            num(plan_.end_grace_s) + " s)";
      start_ready();
      if (!failure_.empty()) return fail_now();
    }
  }

 private:
  struct Proc {
    const deploy::ProcessPlan* plan;
    std::unique_ptr<deploy::ChildProcess> child;
    bool ready = false, done = false, stopped_by_us = false;
    int status = -1;
  };

  static std::string num(double v) {
    char b[32];
    std::snprintf(b, sizeof b, "%g", v);
    return b;
  }
  double elapsed() const { return std::chrono::duration<double>(Clock::now() - t0_).count(); }
  void say(const std::string& s) { out_.say(s); }
  Proc* find(const std::string& name) {
    for (auto& p : procs_) {
      if (p.plan->name == name) return &p;
    }
    return nullptr;
  }
  fs::path in_root(const std::string& p) const {
    return fs::path(p).is_absolute() ? fs::path(p) : fs::path(plan_.root) / p;
  }

  void start(Proc& p) {
    if (!p.plan->ready_file.empty()) {
      std::error_code ec;
      fs::remove(in_root(p.plan->ready_file), ec);  // a stale one would look ready at once
    }
    deploy::ProcessSpec spec;
    spec.name = p.plan->name;
    spec.exe = exes_.at(p.plan->name);
    spec.args = p.plan->args;
    spec.cwd = plan_.root;
    spec.env = p.plan->env;
    spec.env["CYCLONEDDS_URI"] = "file://" + (run_abs_ / "cyclonedds.xml").string();
    spec.capture = true;
    p.child = std::make_unique<deploy::ChildProcess>(spec);
    out_.add(*p.child, (run_abs_ / "logs" / (p.plan->name + ".log")).string());
    say("started " + p.plan->name + " (pid " + std::to_string(p.child->pid()) +
        "): " + p.plan->program + " " + join(p.plan->args));
  }

  /// Starts whatever has its `after` ready; readiness; the startup timeout.
  void start_ready() {
    for (auto& p : procs_) {
      if (p.child) continue;
      bool deps = true;
      for (const auto& a : p.plan->after) deps = deps && find(a)->ready;
      if (deps) start(p);
    }
    for (auto& p : procs_) {
      if (p.child && !p.ready) {
        std::error_code ec;
        p.ready = p.plan->ready_file.empty() || fs::exists(in_root(p.plan->ready_file), ec);
        if (p.ready && !p.plan->ready_file.empty())
          say(p.plan->name + " is ready (" + p.plan->ready_file + ")");
      }
    }
    bool waiting = false;
    for (auto& p : procs_) waiting = waiting || !p.child;
    if (waiting && elapsed() > plan_.startup_timeout_s) {
      for (auto& p : procs_) {
        if (p.child && !p.ready && !p.done)
          failure_ = p.plan->name + ": " + p.plan->ready_file +
                     " did not appear within startup_timeout_s = " + num(plan_.startup_timeout_s) +
                     " s";
      }
    }
  }

  /// Collects exits and judges them.
  void reap() {
    for (auto& p : procs_) {
      if (!p.child || p.done) continue;
      const auto st = p.child->poll();
      if (!st) continue;
      out_.drain(*p.child);
      p.done = true;
      p.status = *st;
      if (plan_.only) continue;
      if (p.stopped_by_us) continue;
      const std::string what = deploy::describe_exit(p.plan->name, *st);
      if (*st != 0) {
        if (failure_.empty()) failure_ = what;
      } else if (p.plan->exit == ExitRole::kEndsRun && !ending_) {
        say(p.plan->name + " finished (status 0): the run is over, waiting for the others to end");
        ending_ = true;
        end_deadline_ = Clock::now() + std::chrono::duration_cast<Clock::duration>(
                                           std::chrono::duration<double>(plan_.end_grace_s));
      } else if (!ending_ && p.plan->exit == ExitRole::kFollowsRun && has_end_ && !early_exit_) {
        // The services exit when they see the plant's heartbeat STOPPING, which is a moment
        // before the plant process itself exits: the end must follow within end_grace_s.
        say(what + " (it saw the end of the run, expecting it within end_grace_s)");
        early_exit_ = p.plan->name;
        early_deadline_ = Clock::now() + std::chrono::duration_cast<Clock::duration>(
                                             std::chrono::duration<double>(plan_.end_grace_s));
      } else if (!ending_ && p.plan->exit == ExitRole::kFollowsRun && has_end_) {
        say(what);
      } else if (!ending_ && failure_.empty()) {
        failure_ = p.plan->name + " exited (status 0) before the end of the run";
      } else {
        say(what);
      }
    }
  }

  /// After the `ends_run` process: -1 while waiting, else the exit code.
  int continue_ending() {
    const auto peer = [](const Proc& p) { return p.plan->exit != ExitRole::kUntilStopped; };
    bool peers_left = false;
    for (auto& p : procs_) peers_left = peers_left || (p.child && !p.done && peer(p));
    if (peers_left && Clock::now() < end_deadline_) return -1;
    if (peers_left) {
      say("still running " + num(plan_.end_grace_s) +
          " s (end_grace_s) after the end of the run: stopping them");
      stop_where(peer, true);
    }
    idle(0.3);  // the last samples into the recorder
    stop_where([&](const Proc& p) { return !peer(p); }, true);
    if (!failure_.empty()) return -1;
    say("run ended normally; every process exited cleanly");
    return 0;
  }

  /// Pumps output and collects exits for `seconds`.
  void idle(double seconds) {
    const auto end = Clock::now() + std::chrono::duration<double>(seconds);
    while (Clock::now() < end) {
      out_.pump(20);
      reap();
    }
  }

  /// SIGINT to the running processes `which` selects, SIGKILL to those left after
  /// stop_grace_s (at once after a second Ctrl-C). `judge`: a process that had to be killed or
  /// crashed while stopping is a failure; an exit status is not (the plant says 1 for a run it
  /// did not finish).
  template <typename Pred>
  void stop_where(Pred which, bool judge) {
    std::vector<Proc*> set;
    for (auto& p : procs_) {
      if (p.child && !p.done && which(p)) {
        p.stopped_by_us = true;
        p.child->signal(SIGINT);
        set.push_back(&p);
      }
    }
    if (set.empty()) return;
    const auto end = Clock::now() + std::chrono::duration<double>(plan_.stop_grace_s);
    const int signals_before = signals_.count();
    for (;;) {
      out_.pump(20);
      reap();
      bool left = false;
      for (Proc* p : set) left = left || !p->done;
      if (!left) break;
      if (Clock::now() >= end || signals_.count() > signals_before) {  // Ctrl-C again: now
        for (Proc* p : set) {
          if (!p->done) {
            say(p->plan->name + " still running after SIGINT: SIGKILL");
            p->child->signal(SIGKILL);
          }
        }
        for (Proc* p : set) {
          if (!p->done) p->child->wait(5);
        }
        reap();
        break;
      }
    }
    for (Proc* p : set) {
      const bool clean = p->status < 128 || p->status == 128 + SIGINT;
      say(p->plan->name + " stopped (" + deploy::describe_status(p->status) + ")");
      if (judge && !clean && failure_.empty())
        failure_ = deploy::describe_exit(p->plan->name, p->status) + " when stopped";
    }
  }

  /// Services first, then the until_stopped ones (the recorder keeps recording the stop).
  void stop_all(bool interrupted) {
    stop_where([](const Proc& p) { return p.plan->exit != ExitRole::kUntilStopped; }, !interrupted);
    stop_where([](const Proc& p) { return p.plan->exit == ExitRole::kUntilStopped; }, !interrupted);
  }

  /// Stops the others (unless done already) and throws the failure.
  int fail_now(bool stop_others = true) {
    const std::string why = failure_;
    say("failure: " + why + (stop_others ? "; stopping the others" : ""));
    if (stop_others) {
      const std::string keep = failure_;
      stop_all(true);
      failure_ = keep;
    }
    throw std::runtime_error(why + " (deployment " + plan_.deployment + ", logs in " +
                             (run_abs_ / "logs").string() + ")");
  }

  const deploy::Plan& plan_;
  std::map<std::string, std::string> exes_;
  fs::path run_abs_;
  double duration_s_;
  std::vector<Proc> procs_;
  deploy::OutputPump out_;
  deploy::StopSignals signals_;
  Clock::time_point t0_;
  bool ending_ = false;
  Clock::time_point end_deadline_;
  bool has_end_ = false;                   ///< some process is ends_run
  std::optional<std::string> early_exit_;  ///< a follows_run that left before the end
  Clock::time_point early_deadline_;
  std::string failure_;
};

/// This executable's path ("" when /proc/self/exe cannot be read).
std::string self_executable() {
  std::error_code ec;
  const fs::path p = fs::read_symlink("/proc/self/exe", ec);
  return ec ? std::string() : p.string();
}

int run_launch(const LaunchArgs& a) {
  const std::string root = fs::absolute(a.root).lexically_normal().string();
  const std::string file = deploy::find_deployment(a.deployment, root);
  const deploy::Deployment d = deploy::load_deployment(file);
  deploy::Overrides o;
  if (a.domain >= 0) o.domain_id = a.domain;
  if (a.tag_set) o.tag = a.tag;
  if (!a.run_dir.empty()) {
    o.run_dir = fs::absolute(a.run_dir).lexically_normal().string();
  } else if (!a.dry_run) {
    const fs::path rd =
        fs::path(d.run_dir).is_absolute() ? fs::path(d.run_dir) : fs::path(root) / d.run_dir;
    o.run_dir = new_run_dir(rd.parent_path().string(), rd.filename().string());
  }
  o.only = a.only;
  o.processes = a.processes;
  std::string sec = a.security_dir;
  if (sec.empty()) {
    if (const char* e = std::getenv("HASEL_SECURITY_DIR"); e != nullptr) sec = e;
  }
  if (!sec.empty()) {
    o.security_dir = fs::absolute(sec).lexically_normal().string();
    if (!a.dry_run && !fs::exists(fs::path(o.security_dir) / "governance.p7s"))
      throw std::runtime_error("--security " + sec +
                               ": no governance.p7s there (`hasel security init " + sec +
                               "` creates the material)");
    // The processes get only their own identity's folder (the plan's
    // HASEL_SECURITY_IDENTITY_DIR), not the folder of every key through this one's environment.
    unsetenv("HASEL_SECURITY_DIR");
  }
  deploy::Plan plan = deploy::make_plan(d, root, o);
  if (a.overwrite) {
    for (auto& p : plan.processes)
      if (p.program == "recorder") p.args.push_back("--overwrite");
  }
  const fs::path run_abs =
      fs::path(plan.run_dir).is_absolute() ? fs::path(plan.run_dir) : fs::path(root) / plan.run_dir;
  const std::string uri = "file://" + (run_abs / "cyclonedds.xml").string();

  const std::string bin = a.bin_dir.empty() ? deploy::services_dir_beside_self() : a.bin_dir;
  std::map<std::string, std::string> exes;
  for (const auto& p : plan.processes) {
    // A container is this tool (`hasel container`): the executable running now.
    const std::string e =
        p.program == "hasel" ? self_executable() : deploy::find_executable(p.program, bin);
    if (!e.empty()) exes[p.name] = e;
  }
  if (a.dry_run) {
    std::printf("%s\n", deploy::plan_json(plan, uri, exes).dump(2).c_str());
    return 0;
  }
  for (const auto& p : plan.processes) {
    if (!exes.count(p.name))
      throw std::runtime_error(p.name + ": program " + p.program + " not found under " + bin +
                               " nor on PATH (build it, or pass --bin-dir)");
  }
  fs::create_directories(run_abs / "logs");
  std::ofstream(run_abs / "cyclonedds.xml") << deploy::render_cyclone_file(plan);
  std::ofstream(run_abs / "launch_plan.json") << deploy::plan_json(plan, uri, exes).dump(2) << "\n";
  for (const auto& p : plan.processes) {
    std::error_code ec;
    const fs::path ready = fs::path(p.ready_file).is_absolute() ? fs::path(p.ready_file)
                                                                : fs::path(root) / p.ready_file;
    if (!p.ready_file.empty() && fs::exists(ready, ec) && !a.overwrite)
      throw std::runtime_error(ready.string() + ": exists (" + p.name +
                               "'s output; a recording is never replaced without --overwrite)");
  }
  struct IioTrees {  // removed however the run ends
    std::vector<std::string> roots;
    ~IioTrees() {
      for (const auto& r : roots) remove_iio_tree(r);
    }
  } trees;
  for (const auto& p : plan.processes) {
    const auto it = p.env.find("HASEL_IIO_ROOT");
    if (it != p.env.end()) trees.roots.push_back(it->second);
  }
  std::unique_ptr<deploy::ChildProcess> dashboard;  // an observer: not part of the plan
  if (a.dashboard || a.dashboard_estop) {
    dashboard = start_dashboard_child(
        {"launch",
         plan.domain_id,
         plan.tag,
         plan.partition,
         "",
         (run_abs / "logs" / "dashboard.log").string(),
         a.dashboard_port,
         // Identity observer (operator with the e-stop button)
         // when secured ("" = open).
         {{"CYCLONEDDS_URI", uri},
          {"HASEL_SECURITY_IDENTITY_DIR",
           o.security_dir.empty()
               ? ""
               : o.security_dir + (a.dashboard_estop ? "/operator" : "/observer")}},
         a.dashboard_estop});
  }
  Launcher l(plan, exes, run_abs, a.duration_s);
  const int rc = l.run();
  if (rc != 0 || plan.only) return rc;
  const deploy::Verdict v = judge_launch(plan, run_abs);
  for (const auto& line : v.lines("[launch] run")) std::printf("%s\n", line.c_str());
  std::fflush(stdout);
  if (!v.pass()) {
    if (!plan.health.enforce) {
      std::printf("[launch] health.enforce is false: exit status 0 regardless\n");
    } else {
      throw UnhealthyRun(
          "launch: the run's health verdict failed (thresholds: the 'health' section of " +
          plan.file + "; the figures above)");
    }
  }
  return 0;
}

}  // namespace

void register_launch(CLI::App& app) {
  auto a = std::make_shared<LaunchArgs>();
  auto* sub = app.add_subcommand(
      "launch",
      "start the processes of a deployment (deploy/deployments/<name>.json) on this machine, "
      "as its compose file does; logs prefixed [service]; stops all on Ctrl-C or when one fails");
  sub->add_option("deployment", a->deployment,
                  "deployment name (deploy/deployments/<name>.json) or file")
      ->required();
  sub->add_option("--only", a->only, "start only this service (its `after` is not waited for)");
  sub->add_option("--domain", a->domain,
                  "DDS domain id of every process (default: the deployment's)")
      ->check(CLI::Range(0, 232));
  sub->add_option("--tag", a->tag, "discovery tag [A-Za-z0-9_.-] (default: the deployment's)");
  sub->add_option("--duration", a->duration_s,
                  "stop every process after this many seconds of wall clock (SIGINT; exit 0 unless "
                  "one had to be killed)")
      ->check(checks::kPositive);
  sub->add_option("--run-dir", a->run_dir,
                  "folder for logs and outputs (${run_dir}; default: a new <deployment's run_dir>-"
                  "YYYYMMDD-HHMMSS, results/latest -> it)");
  sub->add_flag("--overwrite", a->overwrite,
                "let the recorder replace an existing recording (with --run-dir)");
  sub->add_option("--bin-dir", a->bin_dir,
                  "folder of the service executables (default: <prefix>/libexec/hasel-rig, or "
                  "<build>/services, beside hasel)");
  sub->add_option("--root", a->root,
                  "data root holding deploy/ ($HASEL_DATA_DIR, else beside hasel): working "
                  "directory of the processes")
      ->capture_default_str();
  sub->add_flag("--dashboard", a->dashboard, "also serve the live dashboard (hasel dashboard)");
  sub->add_flag("--dashboard-estop", a->dashboard_estop,
                "the dashboard with its e-stop button (hasel dashboard --estop; implies "
                "--dashboard; identity DIR/operator when secured)");
  sub->add_option("--dashboard-port", a->dashboard_port, "its port on 127.0.0.1 (0 = any free one)")
      ->capture_default_str()
      ->check(CLI::Range(0, 65535));
  sub->add_option(
      "--security", a->security_dir,
      "DDS Security: the `hasel security init` folder DIR (default: $HASEL_SECURITY_DIR); each "
      "process is given only its own identity's folder, HASEL_SECURITY_IDENTITY_DIR=DIR/<program> "
      "(the dashboard DIR/observer, DIR/operator with --dashboard-estop); required by rig, "
      "rig-emulated and shadow, optional for the "
      "simulations");
  sub->add_flag("--processes", a->processes,
                "ignore the deployment's \"containers\": every service a process of its own");
  sub->add_flag("--dry-run", a->dry_run,
                "print the plan (commands, environment, ...) as JSON and exit");
  sub->callback([a, sub] {
    a->tag_set = sub->count("--tag") > 0;
    const int rc = run_launch(*a);
    if (rc != 0) {
      std::fflush(stdout);
      std::exit(rc);
    }
  });
}

}  // namespace hasel::cli
