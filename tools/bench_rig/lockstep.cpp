// bench_rig [2] and [4]: the lockstep rig's cycles/s and per-hop latencies; five processes vs
// one container.
#include "bench_rig.hpp"

namespace bench {
namespace {

std::map<int64_t, int64_t> by_sample(const std::vector<Stamped>& v) {
  std::map<int64_t, int64_t> m;
  for (const auto& s : v) m.emplace(s.sample_time_ns, s.write_ns);
  return m;
}

}  // namespace

LockstepResult run_lockstep(const char* label, const std::string& dispatch, int domain,
                            const std::string& tag, double lockstep_s, const std::string& dir,
                            double plant_rtol, const std::string& security_dir, bool composed,
                            bool observe_loop) {
  LockstepResult r;
  std::printf("\n[%s] lockstep rig, Fig. 8 ramps, %.1f s simulated (%ld cycles), %s", label,
              lockstep_s, std::lround(lockstep_s / 1e-3) + 1,
              composed ? "one `hasel container` process (the plant's thread runs each tick's chain)"
                       : ("five processes, dispatch " + dispatch).c_str());
  if (!observe_loop) std::printf(", no reader of the loop's topics outside the rig");
  if (plant_rtol > 0) std::printf(", plant rtol %g (informative)", plant_rtol);
  if (!security_dir.empty()) std::printf(", DDS Security on (%s)", security_dir.c_str());
  std::printf("\n");
  fs::create_directories(dir);
  RigRun rig("rig_lockstep.json", domain, tag, lockstep_s, dir, dispatch, plant_rtol, security_dir,
             composed, "", observe_loop);
  const int st = rig.run(lockstep_s * 20 + 120);
  if (st != 0) {
    std::printf("  %s exit status %d (log %s)\n", composed ? "container" : "plant", st,
                rig.log("plant_simulator").c_str());
    return r;
  }
  const json ps = rig.summary("plant_simulator");
  if (ps.is_object()) {
    r.cps = ps.value("cycles_per_s", NAN);
    std::printf(
        "  plant: %s ticks in %.2f s wall: %.0f cycles/s (%.2fx real time at 1 kHz); cycle wall "
        "%s\n",
        ps.value("ticks", json()).dump().c_str(), ps.value("wall_s", NAN), r.cps, r.cps / 1000,
        ps.value("cycle_wall", json()).dump().c_str());
    const std::string integrator = ps.value("integrator", std::string("integrator"));
    std::printf("  plant model compute per tick (%s + sensors): %s, %s %s steps in all\n",
                integrator.c_str(), ps.value("step_compute", json()).dump().c_str(),
                ps.value("sim_steps", json()).dump().c_str(), integrator.c_str());
  }
  if (!observe_loop) return r;  // no hop figures: nothing was received
  const auto adc = by_sample(rig.adc), meas = by_sample(rig.meas), cmd = by_sample(rig.cmd),
             dac = by_sample(rig.dac);
  std::vector<double> h1, h2, h3, h4, cyc, all;
  for (auto it = adc.begin(); it != adc.end(); ++it) {
    const int64_t k = it->first;
    auto m = meas.find(k), c = cmd.find(k), d = dac.find(k);
    if (m != meas.end()) h1.push_back((m->second - it->second) * 1e-3);
    if (m != meas.end() && c != cmd.end()) h2.push_back((c->second - m->second) * 1e-3);
    if (c != cmd.end() && d != dac.end()) h3.push_back((d->second - c->second) * 1e-3);
    auto nx = std::next(it);
    if (nx != adc.end()) {
      cyc.push_back((nx->second - it->second) * 1e-3);
      if (d != dac.end()) h4.push_back((nx->second - d->second) * 1e-3);
    }
  }
  for (auto* v : {&h1, &h2, &h3, &h4})
    for (double x : *v) all.push_back(x);
  std::printf(
      "  received: AdcFrame %zu, Measurement %zu, VoltageCommand %zu, DacCommand %zu (best-effort "
      "reader)\n",
      rig.adc.size(), rig.meas.size(), rig.cmd.size(), rig.dac.size());
  std::printf(
      "  per hop, DDS source timestamp of the output - of the input (DDS + the service's work) "
      "[us]:\n");
  print_stats("AdcFrame -> Measurement (sensor)", stats_of(h1), 1, "us");
  print_stats("Measurement -> VoltageCommand (ctl)", stats_of(h2), 1, "us");
  print_stats("VoltageCommand -> DacCommand (amp)", stats_of(h3), 1, "us");
  print_stats("DacCommand -> next AdcFrame (plant)", stats_of(h4), 1, "us");
  print_stats("all hops", stats_of(all), 1, "us");
  print_stats("cycle (AdcFrame k -> k+1)", stats_of(cyc), 1, "us");
  r.hop_p50_us = stats_of(all).p50;
  r.cycle_p50_us = stats_of(cyc).p50;
  return r;
}

int compare_container(int runs, int domain, const std::string& tag, double lockstep_s,
                      const std::string& dir) {
  std::printf("\n[4] lockstep rig: five processes vs one container, %d alternating run(s) each\n",
              runs);
  // Each write to a reader in another process costs the writer a serialisation and a send;
  // this driver's four readers (for the hop figures) are such readers, so the container also
  // runs without them ([2e]): the loop's own speed, with no one outside it listening.
  std::vector<double> mp, ct, bare, mp_cycle, ct_cycle;
  for (int i = 0; i < runs; ++i) {
    const std::string n = std::to_string(i);
    const LockstepResult a = run_lockstep("2", "listener", domain + 1, tag, lockstep_s,
                                          dir + "/lockstep_mp" + n, 0, "", false);
    const LockstepResult b = run_lockstep("2d", "listener", domain + 10, tag, lockstep_s,
                                          dir + "/lockstep_container" + n, 0, "", true);
    const LockstepResult e = run_lockstep("2e", "listener", domain + 11, tag, lockstep_s,
                                          dir + "/lockstep_container_bare" + n, 0, "", true, false);
    if (!std::isnan(a.cps)) mp.push_back(a.cps);
    if (!std::isnan(b.cps)) ct.push_back(b.cps);
    if (!std::isnan(e.cps)) bare.push_back(e.cps);
    if (!std::isnan(a.cycle_p50_us)) mp_cycle.push_back(a.cycle_p50_us);
    if (!std::isnan(b.cycle_p50_us)) ct_cycle.push_back(b.cycle_p50_us);
  }
  const auto median = [](std::vector<double> v) {
    if (v.empty()) return std::nan("");
    std::sort(v.begin(), v.end());
    return v.size() % 2 ? v[v.size() / 2] : 0.5 * (v[v.size() / 2 - 1] + v[v.size() / 2]);
  };
  const auto list = [](const std::vector<double>& v) {
    std::string s;
    for (double x : v) s += (s.empty() ? "" : ", ") + std::to_string(std::lround(x));
    return s;
  };
  std::printf("\n== container vs processes (figures only, nothing asserted)\n");
  std::printf("  five processes: cycles/s %s; median %.0f (%.2fx real time at 1 kHz)\n",
              list(mp).c_str(), median(mp), median(mp) / 1000);
  std::printf("  one container:  cycles/s %s; median %.0f (%.2fx real time at 1 kHz)\n",
              list(ct).c_str(), median(ct), median(ct) / 1000);
  std::printf("  one container, no reader outside it: cycles/s %s; median %.0f (%.2fx real time)\n",
              list(bare).c_str(), median(bare), median(bare) / 1000);
  if (mp.empty() || ct.empty()) {
    std::printf("  a run failed (logs in %s)\n", dir.c_str());
    return 1;
  }
  std::printf("  cycle median (AdcFrame k -> k+1), median over the runs: %.1f us / %.1f us\n",
              median(mp_cycle), median(ct_cycle));
  std::printf("  container / processes: %.2fx the cycles/s, %.2fx faster cycle median\n",
              median(ct) / median(mp), median(mp_cycle) / median(ct_cycle));
  if (!bare.empty())
    std::printf("  container without / with this driver's readers: %.2fx the cycles/s\n",
                median(bare) / median(ct));
  return 0;
}

}  // namespace bench
