// [6] How late the host wakes real-time threads (bench_rig --host-stalls): a
// deploy::HostStallProbe (one SCHED_FIFO 99 thread per CPU, pinned, waking every 1 ms) with no
// rig, then while the real-time rig (rig_realtime.json, 1 kHz) runs under the real-time options
// of deploy/deployments/sim-realtime-rt.json with keep_cpus_awake false and then true, then with
// no rig again, in one invocation. No
// service runs above priority 80, so nothing in the rig can delay the probe: what does (a
// non-preemptible kernel path, the hypervisor) delays the rig's loop as much, and a delay over
// the amplifier's watchdog (3 periods) trips it. Printed beside the rig's own watchdog trips and
// deadline misses.
#include <cinttypes>

#include "bench_rig.hpp"
#include "hasel/deploy/host_stall_probe.hpp"

namespace bench {

namespace {

struct StallFigures {
  size_t over_3ms = 0, over_10ms = 0;
  double longest_ms = 0;
};

StallFigures figures_of(const std::vector<deploy::HostStallProbe::Stall>& stalls) {
  StallFigures f;
  for (const auto& s : stalls) {
    const double ms = static_cast<double>(s.to_ns - s.from_ns) * 1e-6;
    f.over_3ms += 1;
    f.over_10ms += ms > 10 ? 1 : 0;
    f.longest_ms = std::max(f.longest_ms, ms);
  }
  return f;
}

void print_figures(const char* label, double secs, const StallFigures& f) {
  std::printf("  %-38s %5.1f s: wake-ups > 3 ms late %4zu, > 10 ms %4zu, latest %6.1f ms\n", label,
              secs, f.over_3ms, f.over_10ms, f.longest_ms);
}

StallFigures probe_alone(const char* label, double secs, bool* realtime) {
  const deploy::HostStallProbe probe;
  std::this_thread::sleep_for(std::chrono::duration<double>(secs));
  *realtime = *realtime && probe.realtime();
  const StallFigures f = figures_of(probe.stalls());
  print_figures(label, secs, f);
  return f;
}

}  // namespace

namespace {

struct RigStalls {
  bool ok = false;
  StallFigures probe;
  int64_t watchdog_trips = -1;
  json plant_lateness;
};

RigStalls rig_with_probe(const char* label, int domain, const std::string& tag, double secs,
                         const std::string& dir, const json& realtime, bool* probe_realtime) {
  RigStalls r;
  fs::create_directories(dir);
  RigRun rig("rig_realtime.json", domain, tag, secs, dir, "listener", 0, "", false,
             realtime.dump());
  if (!rig.joined()) return r;
  const deploy::HostStallProbe probe;
  rig.start();
  const int st = rig.finish(secs * 5 + 60);
  *probe_realtime = *probe_realtime && probe.realtime();
  r.probe = figures_of(probe.stalls());
  if (st != 0) {
    std::printf("  plant exit status %d (log %s)\n", st, rig.log("plant_simulator").c_str());
    return r;
  }
  print_figures(label, secs, r.probe);
  const json amp = rig.summary("amplifier_output");
  if (amp.is_object()) r.watchdog_trips = amp.value("watchdog_trips", int64_t{-1});
  const json plant = rig.summary("plant_simulator");
  if (plant.is_object()) r.plant_lateness = plant.value("schedule_lateness", json());
  r.ok = true;
  return r;
}

}  // namespace

int compare_host_stalls(int domain, const std::string& tag, double secs, const std::string& dir) {
  if (secs < 2) {
    std::fprintf(stderr, "bench_rig: --host-stalls needs --realtime-s >= 2\n");
    return 2;
  }
  const std::string deployment =
      std::string(HASEL_SOURCE_DIR) + "/deploy/deployments/sim-realtime-rt.json";
  json awake = json::parse(slurp(deployment)).at("realtime");
  awake["keep_cpus_awake"] = true;
  json idling = awake;
  idling["keep_cpus_awake"] = false;
  std::printf(
      "\n[6] host stalls: a SCHED_FIFO 99 thread per CPU (%ld) waking every 1 ms; the real-time "
      "rig on domains %d, %d under the real-time options of %s, keep_cpus_awake false, then "
      "true\n",
      sysconf(_SC_NPROCESSORS_ONLN), domain, domain + 1, deployment.c_str());
  bool probe_realtime = true;
  const StallFigures before = probe_alone("no rig, before", secs, &probe_realtime);
  const RigStalls idle = rig_with_probe("rig, keep_cpus_awake false", domain, tag, secs,
                                        dir + "/host_stalls_idling", idling, &probe_realtime);
  const RigStalls kept = rig_with_probe("rig, keep_cpus_awake true", domain + 1, tag, secs,
                                        dir + "/host_stalls_awake", awake, &probe_realtime);
  const StallFigures after = probe_alone("no rig, after", secs, &probe_realtime);

  std::printf("\n== host stalls (figures only, nothing asserted)\n");
  if (!probe_realtime)
    std::printf(
        "  the probe did not get SCHED_FIFO 99 on every CPU (not root, no CAP_SYS_NICE): its "
        "figures say nothing about the host\n");
  std::printf(
      "  probe, no rig: latest wake-up late by more than 3 ms: %.1f ms before, %.1f ms "
      "after (0: none)\n",
      before.longest_ms, after.longest_ms);
  for (const auto& [name, r] : {std::pair<const char*, const RigStalls&>{"false", idle},
                                std::pair<const char*, const RigStalls&>{"true", kept}}) {
    if (!r.ok) {
      std::printf("  keep_cpus_awake %s: the rig did not run\n", name);
      continue;
    }
    std::printf(
        "  keep_cpus_awake %-5s: probe wake-ups > 3 ms late %zu (%.1f/s), latest %.1f ms; "
        "amplifier watchdog trips %" PRId64 "; plant schedule lateness %s\n",
        name, r.probe.over_3ms, static_cast<double>(r.probe.over_3ms) / secs, r.probe.longest_ms,
        r.watchdog_trips, r.plant_lateness.dump().c_str());
  }
  return idle.ok && kept.ok ? 0 : 1;
}

}  // namespace bench
