// bench_rig: how close the rig's lockstep loop is to what Cyclone DDS can do on this host.
//
//   1. ddsperf ping/pong (two processes, private domain, the project's loopback configuration
//      from loopback_config_xml() written to a file and passed as CYCLONEDDS_URI): one-way
//      latency (ddsperf reports half the round trip), median and p99.
//   1b. The same ping/pong through hasel::dds (this program forks itself as the pong) with the
//      lockstep streams' QoS and with the real-time control_stream QoS, take + write in a
//      WaitSet thread and in the data-available listener: what the project's layer and a
//      thread wake-up add before any service does work.
//   2. The lockstep rig (five services, rig_lockstep.json on the Fig. 8 ramps): cycles per
//      second and the per-hop latency from the DDS source timestamps (wall clock at each
//      write; the sample times are simulated) along AdcFrame -> Measurement -> VoltageCommand
//      -> DacCommand -> next AdcFrame, matched by sample_time_ns. This process subscribes
//      best-effort (never slows a writer) and joins the start as "bench_driver". [2] with
//      the services' lockstep dispatch (listeners), [2b] the baseline of the same invocation
//      with "dispatch": "waitset", [2c] (informative) [2] with the plant model at the scenario's
//      rtol 1e-6 instead of the services files' 1e-4.
//      The plant's summary gives its model compute per tick.
//   3. The real-time rig at 1 kHz: sensor -> DAC latency (DacCommand write time - AdcFrame
//      sample time, both CLOCK_REALTIME) p50/p99/max, and the plant's own figures.
//
// Targets reported against (not asserted): a lockstep cycle <= 1.5 x (hops per cycle x ddsperf
// median one-way latency); lockstep >= 5x faster than real time at 1 kHz (5000 cycles/s).
//
//   4. (--container-runs N, instead of 1-3) the lockstep rig of [2] as five processes and as
//      one `hasel container` process (the five services as components), N alternating runs
//      each: cycles/s, medians and the ratio container / processes (domains +1 and +10); and
//      the container with no reader of the loop's topics outside it (+11).
//
//   5. (--security-cost, instead of 1-3) what DDS Security costs the real-time rig: the host
//      with no rig, the rig of [3] open (domain + 11) and secured (domain + 9), the host with
//      no rig again; the services' CPU standing and running, the host's, the latency
//      (security_cost.cpp).
//   6. (--host-stalls, instead of 1-3) how late the host wakes a SCHED_FIFO 99 thread per CPU:
//      with no rig, beside the rig of [3] under sim-realtime-rt's options with keep_cpus_awake
//      false (domain + 12) and true (domain + 13), with no rig again (host_stalls.cpp).
//
//   bench_rig [--ddsperf-s 5] [--lockstep-s 3] [--realtime-s 3] [--domain 60]
//             [--security-compare]   also [2s]: [2] under DDS Security, the ratio secured / open
//             [--security-cost]      only [5]: the real-time rig secured vs open, and idle
//             [--container-runs N]   only [4]: five processes vs one container
//             [--host-stalls]        only [6]: the host's late wake-ups, with and without the rig
#include "bench_rig.hpp"

#include <unistd.h>

using namespace bench;

int main(int argc, char** argv) {
  if (argc == 6 && std::string(argv[1]) == "--pong")
    return run_pong(std::atoi(argv[2]), argv[3], argv[4], argv[5]);
  double ddsperf_s = 5, lockstep_s = 3, realtime_s = 3;
  int domain = 60, container_runs = 0;
  bool security_compare = false, security_cost = false, host_stalls = false;
  const char* usage =
      "usage: bench_rig [--ddsperf-s 5] [--lockstep-s 3] [--realtime-s 3] [--domain 60] "
      "[--security-compare] [--security-cost] [--host-stalls] [--container-runs N]\n";
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--security-compare") {
      security_compare = true;
      continue;
    }
    if (a == "--security-cost") {
      security_cost = true;
      continue;
    }
    if (a == "--host-stalls") {
      host_stalls = true;
      continue;
    }
    if (i + 1 >= argc) {
      std::fprintf(stderr, "bench_rig: %s needs a value\n%s", a.c_str(), usage);
      return 2;
    }
    const char* v = argv[++i];
    if (a == "--ddsperf-s")
      ddsperf_s = std::atof(v);
    else if (a == "--lockstep-s")
      lockstep_s = std::atof(v);
    else if (a == "--realtime-s")
      realtime_s = std::atof(v);
    else if (a == "--domain")
      domain = std::atoi(v);
    else if (a == "--container-runs")
      container_runs = std::atoi(v);
    else {
      std::fprintf(stderr, "bench_rig: unknown option %s\n%s", a.c_str(), usage);
      return 2;
    }
  }
  // The secured run's domain id: Cyclone 0.10's access control parses ids up to 230 only.
  const int secure_domain = domain + 9;
  if ((security_compare || security_cost) && secure_domain > 230) {
    std::fprintf(stderr,
                 "bench_rig: the secured rig runs on domain %d (--domain + 9), above the 230 "
                 "DDS Security allows\n",
                 secure_domain);
    return 2;
  }
  const std::string tag = "benchrig-" + std::to_string(getpid());
  const std::string dir = (fs::temp_directory_path() / ("hasel_" + tag)).string();
  fs::create_directories(dir);
  dds::LoopbackOptions net;
  net.tag = tag;
  const std::string xml_path = dir + "/cyclonedds.xml";
  std::ofstream(xml_path) << dds::loopback_config_xml(net);
  std::printf(
      "bench_rig: loopback Cyclone config %s (tag %s), domains %d (ddsperf), %d (lockstep), %d "
      "(realtime), %d-%d (hasel ping/pong); logs in %s\n",
      xml_path.c_str(), tag.c_str(), domain, domain + 1, domain + 2, domain + 3, domain + 6,
      dir.c_str());
  std::printf(
      "  (domains %d, %d: the lockstep baseline with waitset dispatch, the plant at rtol 1e-6)\n",
      domain + 7, domain + 8);
  if (security_compare) std::printf("  (domain %d: [2] under DDS Security)\n", secure_domain);

  if (container_runs > 0) return compare_container(container_runs, domain, tag, lockstep_s, dir);
  if (security_cost) return compare_security_cost(domain, secure_domain, tag, realtime_s, dir);
  if (host_stalls) return compare_host_stalls(domain + 12, tag, realtime_s, dir);

  // 1. ddsperf
  std::printf(
      "\n[1] ddsperf ping/pong, %.0f s, one-way latency (half round trip), reliable, KS 12 B\n",
      ddsperf_s);
  fs::create_directories(dir + "/ddsperf");
  const DdsperfResult dp = run_ddsperf(domain, xml_path, ddsperf_s, dir + "/ddsperf");
  if (dp.ok)
    std::printf(
        "  one-way latency: median %.1f us, p99 %.1f us (medians over %d 1-s intervals), max %.1f "
        "us, %ld round trips\n",
        dp.p50_us, dp.p99_us, dp.intervals, dp.max_us, dp.count);

  // 1b. the project's DDS layer, same config: the lockstep streams' QoS and the real-time one
  std::printf(
      "\n[1b] hasel::dds ping/pong (AdcFrame -> Measurement: take + write in a WaitSet thread or "
      "in the listener), %.0f s per case, one-way latency (half round trip)\n",
      ddsperf_s);
  PingResult hp, hp_listener;
  int ping_domain = domain + 3;
  for (const char* trigger : {"waitset", "listener"}) {
    for (const char* profile : {"lockstep", "control_stream"}) {
      const PingResult r =
          run_ping(ping_domain++, tag, profile, trigger, ddsperf_s, dir + "/ddsperf");
      if (!r.ok) continue;
      std::printf("  %-8s %-15s one-way median %.1f us, p99 %.1f us, max %.1f us, %zu round trips",
                  trigger, profile, r.one_way_us.p50, r.one_way_us.p99, r.one_way_us.max,
                  r.one_way_us.n);
      if (dp.ok) std::printf(" (%.2fx ddsperf's median)", r.one_way_us.p50 / dp.p50_us);
      std::printf("\n");
      if (std::string(profile) == "lockstep")
        (std::string(trigger) == "listener" ? hp_listener : hp) = r;
    }
  }

  // 2. lockstep: the services as they run (listener dispatch), then the old way (a WaitSet
  // thread woken per input) as the baseline of the same invocation.
  const int kHops =
      4;  // ADC, Measurement, VoltageCommand, DacCommand: sequential DDS hops per cycle
  const LockstepResult ls =
      run_lockstep("2", "listener", domain + 1, tag, lockstep_s, dir + "/lockstep");
  const LockstepResult ls_base =
      run_lockstep("2b", "waitset", domain + 7, tag, lockstep_s, dir + "/lockstep_waitset");
  // Informative: the same loop with the plant model at the scenario's rtol 1e-6 instead of the
  // services files' 1e-4 (closed-loop Fig. 8 in process against rtol 1e-8: stroke within
  // 0.13 um at 1e-4, 4.5 nm at 1e-6; the laser's noise is 1 um), what the fidelity costs.
  // The targets are judged on [2], the rig as deployed.
  const LockstepResult ls_rtol =
      run_lockstep("2c", "listener", domain + 8, tag, lockstep_s, dir + "/lockstep_rtol", 1e-6);
  // 2s. The same as [2] under DDS Security (authentication, access control, encrypted and
  // signed topic data: the material of `hasel security init`), for the ratio secured / open.
  LockstepResult ls_sec;
  if (security_compare) {
    const std::string sec = dir + "/security";
    const std::string cmd = std::string(HASEL_CLI_EXE) + " security init " + sec + " --ca-dir " +
                            dir + "/security-ca >" + dir + "/security-init.log 2>&1";
    if (std::system(cmd.c_str()) != 0) {
      std::printf("\n[2s] hasel security init failed (log %s/security-init.log)\n", dir.c_str());
    } else {
      ls_sec = run_lockstep("2s", "listener", secure_domain, tag, lockstep_s,
                            dir + "/lockstep_secure", 0, sec);
    }
  }
  const double cps = ls.cps, cycle_p50_us = ls.cycle_p50_us, hop_p50_us = ls.hop_p50_us;
  if (!std::isnan(ls.cps) && !std::isnan(ls_base.cps))
    std::printf(
        "\n  listener vs waitset dispatch: %.0f / %.0f cycles/s = %.2fx; per-hop median %.1f / "
        "%.1f us\n",
        ls.cps, ls_base.cps, ls.cps / ls_base.cps, ls.hop_p50_us, ls_base.hop_p50_us);
  if (!std::isnan(ls.cps) && !std::isnan(ls_sec.cps))
    std::printf(
        "  security on vs off: %.0f / %.0f cycles/s = %.2fx; per-hop median %.1f / %.1f us; "
        "cycle median %.1f / %.1f us\n",
        ls_sec.cps, ls.cps, ls_sec.cps / ls.cps, ls_sec.hop_p50_us, ls.hop_p50_us,
        ls_sec.cycle_p50_us, ls.cycle_p50_us);
  if (!std::isnan(ls_rtol.cps))
    std::printf("  plant at rtol 1e-6 (informative): %.0f cycles/s, cycle median %.1f us\n",
                ls_rtol.cps, ls_rtol.cycle_p50_us);

  // 3. realtime
  std::printf("\n[3] real-time rig at 1 kHz, %.1f s\n", realtime_s);
  Stats rt;
  {
    fs::create_directories(dir + "/realtime");
    RigRun rig("rig_realtime.json", domain + 2, tag, realtime_s, dir + "/realtime");
    const int st = rig.run(realtime_s * 5 + 60);
    if (st != 0) {
      std::printf("  plant exit status %d (log %s)\n", st, rig.log("plant_simulator").c_str());
    } else {
      rt = sensor_to_dac_ms(rig);
      print_stats("sensor -> DAC (AdcFrame -> DacCommand write)", rt, 1, "ms");
      const json ps = summary_of(rig.log("plant_simulator"));
      if (ps.is_object())
        std::printf(
            "  plant: %.1f ticks/s; adc_to_dac (at the plant) %s; deadline misses %s; schedule "
            "lateness %s\n",
            ps.value("cycles_per_s", NAN), ps.value("adc_to_dac", json()).dump().c_str(),
            ps.value("deadline_misses", json()).dump().c_str(),
            ps.value("schedule_lateness", json()).dump().c_str());
      const json cs = summary_of(rig.log("controller"));
      if (cs.is_object()) std::printf("  controller: %s\n", cs.dump().c_str());
    }
  }

  // Summary against the targets.
  std::printf("\n== summary (figures only, nothing asserted)\n");
  if (dp.ok) std::printf("  ddsperf one-way median %.1f us, p99 %.1f us\n", dp.p50_us, dp.p99_us);
  if (hp.ok)
    std::printf(
        "  hasel::dds ping/pong (lockstep QoS, waitset) one-way median %.1f us, p99 %.1f us\n",
        hp.one_way_us.p50, hp.one_way_us.p99);
  if (hp_listener.ok)
    std::printf(
        "  hasel::dds ping/pong (lockstep QoS, listener) one-way median %.1f us, p99 %.1f us\n",
        hp_listener.one_way_us.p50, hp_listener.one_way_us.p99);
  if (!std::isnan(hop_p50_us)) {
    std::printf("  lockstep per-hop median %.1f us", hop_p50_us);
    if (dp.ok) std::printf(" = %.2fx the ddsperf median", hop_p50_us / dp.p50_us);
    std::printf("\n");
  }
  if (!std::isnan(cycle_p50_us)) {
    std::printf("  lockstep cycle median %.1f us (%.0f cycles/s overall)\n", cycle_p50_us, cps);
    if (dp.ok) {
      const double target = 1.5 * kHops * dp.p50_us;
      std::printf("  target 1: cycle <= 1.5 x %d hops x %.1f us = %.1f us: %s (%.2fx the target)\n",
                  kHops, dp.p50_us, target, cycle_p50_us <= target ? "MET" : "NOT MET",
                  cycle_p50_us / target);
    }
  }
  if (!std::isnan(cps))
    std::printf("  target 2: >= 5x real time at 1 kHz (5000 cycles/s): %.0f cycles/s = %.2fx: %s\n",
                cps, cps / 1000, cps >= 5000 ? "MET" : "NOT MET");
  if (!std::isnan(ls.cps) && !std::isnan(ls_sec.cps))
    std::printf("  lockstep with DDS Security: %.0f cycles/s = %.2fx the open rig's %.0f\n",
                ls_sec.cps, ls_sec.cps / ls.cps, ls.cps);
  if (rt.n)
    std::printf("  real time 1 kHz sensor -> DAC: p50 %.3f ms, p99 %.3f ms, max %.3f ms\n", rt.p50,
                rt.p99, rt.max);
  return 0;
}
