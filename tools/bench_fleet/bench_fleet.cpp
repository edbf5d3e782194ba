// bench_fleet: one deployment driving N actuators (issue 5 section 5). For each N, the recorder
// and the five services (one process each, serving all N actuators as keyed instances) on the
// Fig. 8 ramps (rig_lockstep.json / rig_realtime.json with actuator_count N):
//   lockstep  cycles per second and per-cycle wall time p50/p99 (the plant's cycle: step all N
//             models, publish, wait for N DacCommands and the 4 peers' CycleDone);
//   realtime  at 1 kHz: loop latency p99 (AdcFrame sample time -> DacCommand write, per
//             actuator sample), deadline misses (loop latency > 1 period, plant ticks started
//             > 1 period late, controller AdcFrame -> VoltageCommand > 1 period), recorder loss
//             (samples missing by sequence gaps per writer and instance).
// Printed against the target "16 actuators at 1 kHz real time with no recorder loss and
// < 0.1 % deadline misses on this 2-core machine", with the load average (the machine is
// shared: the figures move with it).
//
//   bench_fleet [--n 1,4,16] [--lockstep-s 1] [--realtime-s 3] [--domain 232] [--keep]
//               [--composed]   (the five services in one `hasel container` process)
//               [--dispatch auto|listener|waitset]   (the rig file's dispatch, every run)
// Every run uses the one domain id with its own discovery tag (Cyclone allows ids <= 232).
#include <CLI/CLI.hpp>
#include <cstdio>
#include <iostream>

#include "fleet_run.hpp"

using namespace hasel;
using nlohmann::json;

namespace {

const fleet::Executables kExe = fleet::built_executables();

std::string loadavg() {
  std::string s = fleet::slurp("/proc/loadavg");
  const auto p = s.find(' ', s.find(' ', s.find(' ') + 1) + 1);
  return s.substr(0, p);
}

json config(const std::string& file, double duration_s, int n, const std::string& dispatch) {
  json j = fleet::rig_config(HASEL_SOURCE_DIR, file);
  j.erase("actuator_id");
  j["actuator_count"] = n;
  if (!dispatch.empty()) j["dispatch"] = dispatch;
  j["plant_simulator"]["duration_s"] = duration_s;
  j["startup_timeout_s"] = 60;
  return j;
}

double pct(double a, double b) { return b > 0 ? 100.0 * a / b : 0.0; }
double num(const json& j, const char* a, const char* b = nullptr) {
  const json* p = &j;
  if (!p->is_object() || !p->contains(a)) return NAN;
  p = &(*p)[a];
  if (b) {
    if (!p->is_object() || !p->contains(b)) return NAN;
    p = &(*p)[b];
  }
  return p->is_number() ? p->get<double>() : NAN;
}

struct RtRow {
  int n = 0;
  bool ok = false;
  double ticks = 0, loop_p99_us = 0, loop_miss_pct = 0, sched_miss_pct = 0, ctl_p99_us = 0,
         ctl_miss_pct = 0;
  uint64_t lost = 0, received = 0;
  double worst_miss_pct() const { return std::max({loop_miss_pct, sched_miss_pct, ctl_miss_pct}); }
};

}  // namespace

int main(int argc, char** argv) {
  CLI::App app("Many actuators: lockstep and 1 kHz real time for N actuators per deployment.",
               "bench_fleet");
  std::vector<int> ns{1, 4, 16};
  double lockstep_s = 1.0, realtime_s = 3.0;
  int domain = 232;
  bool keep = false, composed = false;
  app.add_option("--n", ns, "actuator counts")->delimiter(',');
  app.add_flag("--composed", composed,
               "the five services as components of one `hasel container` process (the recorder "
               "a process of its own), as deployments with \"containers\" run them");
  app.add_option("--lockstep-s", lockstep_s, "simulated seconds per lockstep run (0: skip)");
  app.add_option("--realtime-s", realtime_s, "wall seconds per real-time run (0: skip)");
  app.add_option("--domain", domain, "DDS domain id (each run has its own discovery tag)")
      ->check(CLI::Range(0, 232));
  app.add_flag("--keep", keep, "keep each run's folder (logs, recording) under /tmp");
  std::string dispatch;
  app.add_option("--dispatch", dispatch,
                 "the rig file's dispatch for every run (default: the file's, auto: listeners in "
                 "lockstep, WaitSet threads in real time)")
      ->check(CLI::IsMember({"auto", "listener", "waitset"}));
  CLI11_PARSE(app, argc, argv);

  std::printf(
      "bench_fleet: %s, dispatch %s; load average at start %s (2 shared cores; figures are "
      "noisy)\n",
      composed ? "composed (one hasel container process + the recorder)"
               : "one process per service",
      dispatch.empty() ? "as in the rig files" : dispatch.c_str(), loadavg().c_str());
  if (lockstep_s > 0) {
    std::printf("\nlockstep, Fig. 8 first %.1f s, with the recorder\n", lockstep_s);
    std::printf("  %4s  %10s  %12s  %12s  %14s  %8s\n", "N", "cycles/s", "cycle p50 ms",
                "cycle p99 ms", "actuator-steps/s", "lost");
    for (int n : ns) {
      fleet::FleetRun run(kExe, "bfl" + std::to_string(n), domain,
                          config("rig_lockstep.json", lockstep_s, n, dispatch), true, composed);
      run.keep = keep;
      const auto st = run.finish(600);
      const json ps = run.summary("plant_simulator");
      if (!st || *st != 0 || !ps.is_object()) {
        std::printf("  %4d  FAILED (plant status %d), logs in %s\n%s\n", n, st.value_or(-1),
                    run.dir().c_str(), run.logs(800).c_str());
        run.keep = true;
        continue;
      }
      recording::RecordingReader r(run.db());
      const auto loss = fleet::losses_of(r);
      const double cps = num(ps, "cycles_per_s");
      std::printf("  %4d  %10.1f  %12.3f  %12.3f  %14.0f  %8llu\n", n, cps,
                  num(ps, "cycle_wall", "p50_us") / 1e3, num(ps, "cycle_wall", "p99_us") / 1e3,
                  cps * n, static_cast<unsigned long long>(loss.total));
    }
  }
  std::vector<RtRow> rows;
  if (realtime_s > 0) {
    std::printf("\nrealtime 1 kHz, Fig. 8 first %.1f s, with the recorder (load average now %s)\n",
                realtime_s, loadavg().c_str());
    std::printf("  %4s  %7s  %12s  %10s  %11s  %11s  %10s  %14s\n", "N", "ticks", "loop p99 ms",
                "loop miss", "sched miss", "ctl p99 ms", "ctl miss", "recorder lost");
    for (int n : ns) {
      fleet::FleetRun run(kExe, "brt" + std::to_string(n), domain,
                          config("rig_realtime.json", realtime_s, n, dispatch), true, composed);
      run.keep = keep;
      const auto st = run.finish(120 + realtime_s);
      const json ps = run.summary("plant_simulator"), cs = run.summary("controller");
      RtRow row;
      row.n = n;
      if (!st || *st != 0 || !ps.is_object() || !cs.is_object()) {
        std::printf("  %4d  FAILED (plant status %d), logs in %s\n%s\n", n, st.value_or(-1),
                    run.dir().c_str(), run.logs(800).c_str());
        run.keep = true;
        rows.push_back(row);
        continue;
      }
      recording::RecordingReader r(run.db());
      const auto loss = fleet::losses_of(r);
      row.ok = true;
      row.ticks = num(ps, "ticks");
      row.loop_p99_us = num(ps, "adc_to_dac", "p99_us");
      row.loop_miss_pct =
          pct(num(ps, "adc_to_dac", "deadline_misses"), num(ps, "adc_to_dac", "count"));
      row.sched_miss_pct = pct(num(ps, "schedule_lateness", "deadline_misses"), row.ticks);
      row.ctl_p99_us = num(cs, "adc_to_command", "p99_us");
      row.ctl_miss_pct =
          pct(num(cs, "adc_to_command", "deadline_misses"), num(cs, "adc_to_command", "count"));
      row.lost = loss.total;
      row.received = loss.received;
      rows.push_back(row);
      std::printf("  %4d  %7.0f  %12.3f  %9.3f%%  %10.3f%%  %11.3f  %9.3f%%  %7llu (%.3f%%)\n", n,
                  row.ticks, row.loop_p99_us / 1e3, row.loop_miss_pct, row.sched_miss_pct,
                  row.ctl_p99_us / 1e3, row.ctl_miss_pct, static_cast<unsigned long long>(row.lost),
                  pct(static_cast<double>(row.lost), static_cast<double>(row.lost + row.received)));
    }
  }
  std::printf(
      "\n(loop = AdcFrame sample time -> DacCommand write per actuator sample, miss > 1 ms; sched "
      "= plant\n"
      " ticks started > 1 period late; ctl = controller AdcFrame -> VoltageCommand, miss > 1 ms; "
      "lost =\n"
      " samples missing by sequence gaps in the recording, all topics)\n");
  for (const auto& row : rows) {
    if (row.n != 16) continue;
    const bool met = row.ok && row.lost == 0 && row.worst_miss_pct() < 0.1;
    std::printf(
        "\ntarget: 16 actuators at 1 kHz real time, no recorder loss, < 0.1 %% deadline misses: "
        "%s\n"
        "  (recorder lost %llu, worst deadline-miss rate %.3f %%; load average at end %s)\n",
        met ? "MET" : "NOT MET", static_cast<unsigned long long>(row.lost), row.worst_miss_pct(),
        loadavg().c_str());
  }
  return 0;
}
