// [5] What DDS Security costs the real-time rig (bench_rig --security-cost): the host with no
// rig (the machine's own load, the baseline every other figure sits on), then the real-time
// rig (rig_realtime.json, 1 kHz) open and under DDS Security, in one invocation, and the host
// with no rig again. For each rig: the five services' CPU time (user + system from
// /proc/<pid>/stat) per second of wall time while they stand joined but idle (the plant waits
// for this driver) and while the loop runs, the host's busy cores in the same windows, and the
// sensor -> DAC latency.
#include <cinttypes>

#include "bench_rig.hpp"

namespace bench {

Stats sensor_to_dac_ms(const RigRun& rig) {
  // The first DacCommand computed from each AdcFrame (the amplifier's period timer also
  // re-sends the last command, with that frame's older source time).
  std::map<int64_t, int64_t> first_dac;
  for (const auto& d : rig.dac) first_dac.emplace(d.source_time_ns, d.write_ns);
  std::vector<double> lat;
  for (const auto& a : rig.adc) {
    auto it = first_dac.find(a.sample_time_ns);
    if (it != first_dac.end()) lat.push_back((it->second - a.sample_time_ns) * 1e-6);
  }
  return stats_of(lat);
}

namespace {

struct Window {
  double services_cores = NAN, host_cores = NAN;
};

struct CostResult {
  bool ok = false;
  Window standing, running;
  Stats latency_ms;
  int64_t watchdog_trips = -1;
};

// The services' CPU and the host's over `secs` of sleep.
Window measure_standing(const RigRun& rig, double secs) {
  const double c0 = rig.services_cpu_s();
  const HostCpu h0 = host_cpu();
  const int64_t t0 = service::monotonic_ns();
  std::this_thread::sleep_for(std::chrono::duration<double>(secs));
  const double wall = (service::monotonic_ns() - t0) * 1e-9;
  return {(rig.services_cpu_s() - c0) / wall, busy_cores(h0, host_cpu())};
}

CostResult run_one(const char* label, int domain, const std::string& tag, double secs,
                   const std::string& dir, const std::string& security_dir) {
  std::printf("\n[%s] real-time rig at 1 kHz, %s, %.1f s (domain %d)\n", label,
              security_dir.empty() ? "open" : "DDS Security on", secs, domain);
  fs::create_directories(dir);
  CostResult r;
  RigRun rig("rig_realtime.json", domain, tag, secs, dir, "listener", 0, security_dir);
  if (!rig.joined()) return r;
  // Discovery (and, secured, the handshakes of every pair) settles before the idle window.
  std::this_thread::sleep_for(std::chrono::seconds(2));
  const double idle_s = std::min(secs, 3.0);
  r.standing = measure_standing(rig, idle_s);
  // The loop's window: from 0.5 s after the start to 0.5 s before the plant's end.
  rig.start();
  const int64_t t_start = service::monotonic_ns();
  const int64_t w0 = t_start + 500'000'000, w1 = t_start + static_cast<int64_t>((secs - 0.5) * 1e9);
  double c0 = 0;
  HostCpu h0;
  int phase = 0;
  const int st = rig.finish(secs * 5 + 60, [&] {
    const int64_t now = service::monotonic_ns();
    if (phase == 0 && now >= w0) {
      c0 = rig.services_cpu_s();
      h0 = host_cpu();
      phase = 1;
    } else if (phase == 1 && now >= w1) {
      const double wall = (now - w0) * 1e-9;
      r.running = {(rig.services_cpu_s() - c0) / wall, busy_cores(h0, host_cpu())};
      phase = 2;
    }
    return phase < 2;
  });
  if (st != 0 || phase < 2) {
    std::printf("  plant exit status %d (log %s)\n", st, rig.log("plant_simulator").c_str());
    return r;
  }
  r.latency_ms = sensor_to_dac_ms(rig);
  const json amp = rig.summary("amplifier_output");
  if (amp.is_object()) r.watchdog_trips = amp.value("watchdog_trips", int64_t{-1});
  r.ok = true;
  std::printf(
      "  standing (joined, plant waiting), %.1f s: services %.3f cores, host %.2f cores busy\n",
      idle_s, r.standing.services_cores, r.standing.host_cores);
  std::printf("  running, %.1f s: services %.3f cores, host %.2f cores busy\n", secs - 1.0,
              r.running.services_cores, r.running.host_cores);
  print_stats("sensor -> DAC (AdcFrame -> DacCommand write)", r.latency_ms, 1, "ms");
  std::printf("  amplifier watchdog trips %" PRId64 "\n", r.watchdog_trips);
  return r;
}

double host_idle_cores(const char* label, double secs) {
  const HostCpu h0 = host_cpu();
  std::this_thread::sleep_for(std::chrono::duration<double>(secs));
  const double c = busy_cores(h0, host_cpu());
  std::printf("\n[%s] host with no rig, %.1f s: %.2f cores busy (of %ld)\n", label, secs, c,
              sysconf(_SC_NPROCESSORS_ONLN));
  return c;
}

}  // namespace

int compare_security_cost(int domain, int secure_domain, const std::string& tag, double secs,
                          const std::string& dir) {
  if (secs < 2) {
    std::fprintf(stderr, "bench_rig: --security-cost needs --realtime-s >= 2\n");
    return 2;
  }
  const std::string sec = dir + "/security";
  const std::string cmd = std::string(HASEL_CLI_EXE) + " security init " + sec + " --ca-dir " +
                          dir + "/security-ca >" + dir + "/security-init.log 2>&1";
  if (std::system(cmd.c_str()) != 0) {
    std::printf("hasel security init failed (log %s/security-init.log)\n", dir.c_str());
    return 1;
  }
  const double idle_before = host_idle_cores("5a", secs);
  const CostResult open = run_one("5b", domain + 11, tag, secs, dir + "/cost_open", "");
  const CostResult secured = run_one("5c", secure_domain, tag, secs, dir + "/cost_secure", sec);
  const double idle_after = host_idle_cores("5d", secs);

  std::printf("\n== security cost at 1 kHz (figures only, nothing asserted)\n");
  std::printf("  host with no rig: %.2f cores busy before, %.2f after\n", idle_before, idle_after);
  if (!open.ok || !secured.ok) {
    std::printf("  a rig did not run to its end: no comparison\n");
    return 1;
  }
  std::printf("  services' CPU standing: open %.3f, secured %.3f cores (%.2fx)\n",
              open.standing.services_cores, secured.standing.services_cores,
              secured.standing.services_cores / open.standing.services_cores);
  std::printf("  services' CPU running:  open %.3f, secured %.3f cores (%.2fx)\n",
              open.running.services_cores, secured.running.services_cores,
              secured.running.services_cores / open.running.services_cores);
  std::printf("  sensor -> DAC p50 / p99: open %.3f / %.3f ms, secured %.3f / %.3f ms\n",
              open.latency_ms.p50, open.latency_ms.p99, secured.latency_ms.p50,
              secured.latency_ms.p99);
  std::printf("  amplifier watchdog trips: open %" PRId64 ", secured %" PRId64 "\n",
              open.watchdog_trips, secured.watchdog_trips);
  return 0;
}

}  // namespace bench
