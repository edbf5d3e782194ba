// The reference_generator service on DDS (see main.cpp for what it does and services/README.md for
// its configuration).
#include "reference_generator_dds.hpp"

#include <deque>
#include <iostream>
#include <vector>

#include "hasel/control/config_files.hpp"
#include "hasel/service/cycle_done.hpp"
#include "hasel/service/log_line.hpp"
#include "hasel/service/runtime.hpp"
#include "reference_generator_node.hpp"

namespace hasel::services {

using namespace hasel::service;

int run_reference_generator(const Options& opt, Signals& sig) {
  const Common c = load_common(opt, "reference_generator");
  c.section.allow_only({"scenario", "rate_Hz", "start_with_plant", "actuators", "actuator_count"});
  const bool start_with_plant = c.section.boolean("start_with_plant", true);
  const std::string scen =
      c.section.has("scenario") ? c.section.path("scenario") : c.root.path("scenario");
  const auto sf = control::load_scenario_file(scen);
  const double rate = c.section.number("rate_Hz", 1.0 / c.period_s, 1.0, 100000.0);
  std::deque<services::ReferenceGeneratorNode> nodes;  // one per actuator, same trajectory
  for (uint32_t a : c.actuators) nodes.emplace_back(sf.config.reference, a);

  Shell sh(c, sig);
  auto& pp = sh.participant();
  dds::Topic<msg::Reference> ref_t(pp);
  dds::DataWriter<msg::Reference> ref_w(pp, ref_t, stream_qos<msg::Reference>(c.mode, c.partition));
  LatencyStats stats;
  if (c.mode == Mode::kLockstep) {
    dds::Topic<msg::ClockTick> tick_t(pp);
    dds::DataReader<msg::ClockTick> tick_r(pp, tick_t,
                                           stream_qos<msg::ClockTick>(c.mode, c.partition));
    dds::Topic<msg::CycleDone> done_t(pp);
    dds::DataWriter<msg::CycleDone> done_w(pp, done_t,
                                           stream_qos<msg::CycleDone>(c.mode, c.partition));
    sh.listen(tick_r);
    require_matched(tick_r, "ClockTick input", c.startup_timeout_s, sig);
    require_matched(ref_w, "Reference output", c.startup_timeout_s, sig);
    require_matched(done_w, "CycleDone output", c.startup_timeout_s, sig);
    sh.set_running();
    CycleDoneTally done_tally(c.instance, c.actuator, c.actuators.size());  // one per process
    // One processing step: in the ClockTick listener, and in the main thread after each wake-up.
    const auto step = [&] {
      const auto ticks = tick_r.take();
      if (!ticks.empty()) sh.input_seen();
      for (const auto& t : ticks) {
        const int64_t t0 = monotonic_ns();
        for (auto& node : nodes) {
          ref_w.write(node.step(static_cast<double>(t.sample_time_ns) * 1e-9, t.sample_time_ns,
                                t.sample_time_ns));
        }
        done_w.write(done_tally.all_done(t.tick, t.sample_time_ns));
        stats.add(monotonic_ns() - t0);
      }
    };
    auto dispatch = sh.dispatch(step);
    while (sh.wait(std::chrono::milliseconds(50))) {
      sh.step();
      auto lk = sh.lock();
      sh.check_inactivity("ClockTick");
    }
  } else {
    require_matched(ref_w, "Reference output", c.startup_timeout_s, sig);
    sh.set_running();
    const std::string plant =
        instance_name("plant_simulator", actuators_of(c.root, "plant_simulator", c.cli_actuator));
    // Wait for the plant's loop.
    while (start_with_plant && !sh.peers().running(plant)) {
      if (!sh.wait(std::chrono::milliseconds(20))) break;
      sh.check_inactivity("RUNNING plant simulator");
    }
    // The plant's t = 0 (its heartbeat's run start), so that a generator restarted mid-run
    // resumes at the run's present time, not at the scenario's beginning.
    int64_t t0 = realtime_ns();
    if (start_with_plant) {
      const int64_t plant_t0 = sh.peers().run_start_ns(plant);
      if (plant_t0 > 0 && plant_t0 <= t0) {
        t0 = plant_t0;
        service::LogLine() << c.instance << ": scenario time from " << plant
                           << "'s run start: t = " << static_cast<double>(realtime_ns() - t0) * 1e-9
                           << " s";
      } else {
        service::LogLine() << c.instance << ": " << plant << " gives no run start: t = 0 now";
      }
    }
    const int64_t period = static_cast<int64_t>(1e9 / rate);
    PeriodicSchedule sched(period);
    sched.start(monotonic_ns());
    while (!sig.stop_requested()) {
      const int64_t now_m = monotonic_ns();
      if (now_m < sched.next_deadline()) {
        if (!sh.wait_period(sched.next_deadline())) break;
        continue;
      }
      sched.tick(now_m, &stats);
      const int64_t now = realtime_ns();
      for (auto& node : nodes)
        ref_w.write(node.step(static_cast<double>(now - t0) * 1e-9, now, now));
    }
  }
  // One write: the services of a container share stderr.
  std::cerr << (c.instance + ": exit (" + (sh.end_reason.empty() ? "done" : sh.end_reason) + ")\n");
  print_summary(c,
                {{"mode", to_string(c.mode)},
                 {"actuators", c.actuators.size()},
                 {"published", nodes.size() * nodes.front().published()},
                 {c.mode == Mode::kLockstep ? "compute" : "schedule_lateness", stats.summary()}});
  return sh.finish();
}

}  // namespace hasel::services
