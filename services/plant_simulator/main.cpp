// plant_simulator service: hasel/dev/dac_command -> amplifier model -> PH model (CVODE) ->
// hasel/dev/adc_frame, hasel/sim/truth, hasel/eng/load_event. The clock master:
//   lockstep: publishes ClockTick k + AdcFrame k, waits for DacCommand k and CycleDone k from
//             every peer, then advances to t_{k+1} (as fast as the loop allows);
//   realtime: ticks at 1/period_s on the wall clock with the latest DacCommand.
// Ends after the scenario's duration (or duration_s), announcing STOPPING in its heartbeat.
#include <time.h>

#include <algorithm>
#include <cmath>
#include <iostream>
#include <set>

#include "calibration_config.hpp"
#include "hasel/control/config_files.hpp"
#include "hasel/service/runtime.hpp"
#include "plant_simulator_node.hpp"

using namespace hasel;
using namespace hasel::service;

int main(int argc, char** argv) {
  Signals& sig = Signals::install();
  const auto opt = parse_args(argc, argv, "plant_simulator",
                              "Simulated rig and clock master: DacCommand -> AdcFrame, SimTruth.");
  if (!opt) return 0;
  return run_main("plant_simulator", [&] {
    const Common c = load_common(*opt, "plant_simulator");
    const Config& s = c.section;
    s.allow_only({"scenario", "duration_s", "seed", "peers", "wait_for", "hardware", "adc_bits",
                  "adc_range_V", "laser_dropouts"});
    const std::string scen = s.has("scenario") ? s.path("scenario") : c.root.path("scenario");
    const auto sf = control::load_scenario_file(scen);
    services::PlantSimulatorConfig cfg;
    cfg.actuator_id = c.actuator;
    cfg.plant = sf.config.plant;
    cfg.sensors = sf.config.sensors;
    cfg.amplifier = sf.config.amplifier;
    cfg.start_m = sf.config.start_m;
    cfg.period_ns = c.period_ns;
    if (s.has("seed")) cfg.sensors.seed = static_cast<unsigned>(s.integer("seed", 1, 0, 4294967295LL));
    if (opt->seed) cfg.sensors.seed = static_cast<unsigned>(*opt->seed);
    cfg.hardware = services::parse_calibration(s.has("hardware") ? s.section("hardware")
                                                                  : c.root.section("calibration"));
    cfg.adc_bits = static_cast<int>(s.integer("adc_bits", 16, 8, 24));
    cfg.adc_range_V = s.number("adc_range_V", 10.0, 1.0, 100.0);
    if (s.has("laser_dropouts")) {
      const auto& arr = s.raw().at("laser_dropouts");
      if (!arr.is_array()) s.fail("laser_dropouts", "expected an array");
      for (size_t i = 0; i < arr.size(); ++i) {
        Config e(arr[i], c.root.file(), s.key_name("laser_dropouts[" + std::to_string(i) + "]"), ".");
        cfg.laser_dropouts.push_back({e.number("t_s", std::nullopt, 0, 1e6), e.number("duration_s", std::nullopt, 0, 1e6)});
      }
    }
    double duration = sf.config.duration_s > 0 ? sf.config.duration_s : sf.config.reference.duration_s();
    if (c.root.has("duration_s")) duration = c.root.number("duration_s", 0.0, 0.0, 1e6);
    if (s.has("duration_s")) duration = s.number("duration_s", 0.0, 0.0, 1e6);
    const uint64_t n = static_cast<uint64_t>(std::floor(duration / c.period_s + 1e-9));
    std::vector<std::string> peers;
    for (const auto& k : s.strings("peers", std::vector<std::string>{"reference_generator", "sensor_acquisition",
                                                                      "controller", "amplifier_output"})) {
      peers.push_back(instance_name(k, c.actuator));
    }
    std::vector<std::string> wait_for = peers;
    for (const auto& w : s.strings("wait_for", std::vector<std::string>{})) wait_for.push_back(w);
    services::PlantSimulatorNode node(cfg);

    Shell sh(c, sig);
    sh.end_with_plant = false;
    auto& pp = sh.participant();
    dds::Topic<msg::AdcFrame> adc_t(pp);
    dds::DataWriter<msg::AdcFrame> adc_w(pp, adc_t, stream_qos<msg::AdcFrame>(c.mode, c.partition));
    dds::Topic<msg::SimTruth> truth_t(pp);
    dds::DataWriter<msg::SimTruth> truth_w(pp, truth_t, stream_qos<msg::SimTruth>(c.mode, c.partition));
    dds::Topic<msg::LoadEvent> load_t(pp);
    dds::DataWriter<msg::LoadEvent> load_w(pp, load_t);
    dds::Topic<msg::DacCommand> dac_t(pp);
    dds::DataReader<msg::DacCommand> dac_r(pp, dac_t, stream_qos<msg::DacCommand>(c.mode, c.partition));
    dds::Topic<msg::ClockTick> tick_t(pp);
    dds::Topic<msg::CycleDone> done_t(pp);
    std::unique_ptr<dds::DataWriter<msg::ClockTick>> tick_w;
    std::unique_ptr<dds::DataReader<msg::CycleDone>> done_r;
    sh.attach(dac_r);
    if (c.mode == Mode::kLockstep) {
      tick_w = std::make_unique<dds::DataWriter<msg::ClockTick>>(pp, tick_t, stream_qos<msg::ClockTick>(c.mode, c.partition));
      done_r = std::make_unique<dds::DataReader<msg::CycleDone>>(pp, done_t, stream_qos<msg::CycleDone>(c.mode, c.partition));
      sh.attach(*done_r);
      require_matched(*tick_w, "ClockTick output", c.startup_timeout_s, sig);
      require_matched(*done_r, "CycleDone input", c.startup_timeout_s, sig);
      require_matched(dac_r, "DacCommand input", c.startup_timeout_s, sig);
    }
    require_matched(adc_w, "AdcFrame output", c.startup_timeout_s, sig);
    // Every peer RUNNING (its endpoints matched) before the clock starts.
    const int64_t t_wait = monotonic_ns();
    for (;;) {
      sh.peers().poll();
      if (sh.peers().missing(wait_for).empty()) break;
      if (!sh.wait(std::chrono::milliseconds(20))) return 0;
      if (monotonic_ns() - t_wait > static_cast<int64_t>(c.startup_timeout_s * 1e9)) {
        std::string m;
        for (const auto& x : sh.peers().missing(wait_for)) m += " " + x;
        throw PeerTimeout("peers not RUNNING after startup_timeout_s = " +
                          std::to_string(c.startup_timeout_s) + " s:" + m);
      }
    }
    sh.set_running();
    std::cerr << c.instance << ": " << to_string(c.mode) << " run of " << n + 1 << " ticks, seed "
              << cfg.sensors.seed << "\n";
    LatencyStats cycle;   // lockstep: wall time per cycle; realtime: ADC -> DAC loop latency
    LatencyStats sched_stats;
    uint64_t ticks = 0, load_events = 0;
    const auto publish = [&](const services::PlantSimulatorNode::Output& o, uint64_t k, int64_t stamp) {
      for (const auto& e : o.load_events) {
        load_w.write(e);
        ++load_events;
      }
      truth_w.write(o.truth);
      if (tick_w) {
        msg::ClockTick t{};
        t.seq = k;
        t.sample_time_ns = t.source_time_ns = stamp;
        t.tick = k;
        t.dt_ns = c.period_ns;
        tick_w->write(t);
      }
      adc_w.write(o.adc);
    };
    const int64_t wall0 = monotonic_ns();
    bool aborted = false;
    if (c.mode == Mode::kLockstep) {
      for (uint64_t k = 0; k <= n && !aborted; ++k) {
        const int64_t c0 = monotonic_ns();
        const int64_t tk = static_cast<int64_t>(k) * c.period_ns;
        publish(node.step(k, tk), k, tk);
        std::set<std::string> done;
        bool have_dac = false;
        int64_t last_progress = monotonic_ns();
        while (!(have_dac && done.size() >= peers.size())) {
          if (!sh.wait(std::chrono::milliseconds(50))) {
            aborted = true;
            break;
          }
          for (const auto& d : dac_r.take()) {
            if (d.actuator_id == c.actuator && d.sample_time_ns == tk) {
              node.on_dac(d);
              have_dac = true;
              last_progress = monotonic_ns();
            }
          }
          for (const auto& d : done_r->take()) {
            const std::string who(dds::get_string(d.service));
            if (d.tick == k && std::find(peers.begin(), peers.end(), who) != peers.end()) {
              done.insert(who);
              last_progress = monotonic_ns();
            }
          }
          if (monotonic_ns() - last_progress > static_cast<int64_t>(c.peer_timeout_s * 1e9)) {
            std::string m = have_dac ? "" : " DacCommand";
            for (const auto& p : peers) {
              if (!done.count(p)) m += " " + p;
            }
            throw PeerTimeout("tick " + std::to_string(k) + ": nothing from" + m + " for peer_timeout_s = " +
                              std::to_string(c.peer_timeout_s) + " s (peer dead?)");
          }
        }
        if (!aborted) {
          ++ticks;
          cycle.add(monotonic_ns() - c0);
        }
      }
    } else {
      PeriodicSchedule sched(c.period_ns);
      sched.start(monotonic_ns());
      for (uint64_t k = 0; k <= n; ++k) {
        for (;;) {
          const int64_t now = monotonic_ns();
          if (now >= sched.next_deadline()) break;
          timespec ts{static_cast<time_t>(sched.next_deadline() / 1000000000),
                      static_cast<long>(sched.next_deadline() % 1000000000)};
          clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, nullptr);
        }
        if (sig.stop_requested()) {
          aborted = true;
          break;
        }
        sched.tick(monotonic_ns(), &sched_stats);
        for (const auto& d : dac_r.take()) {
          if (d.actuator_id != c.actuator) continue;
          node.on_dac(d);
          // ADC frame -> DAC output (amplifier's clock): must fit in one period.
          cycle.add(d.sample_time_ns - d.source_time_ns, c.period_ns);
        }
        const int64_t stamp = realtime_ns();
        publish(node.step(k, stamp), k, stamp);
        ++ticks;
      }
    }
    const double wall = static_cast<double>(monotonic_ns() - wall0) * 1e-9;
    sh.heartbeat().set_state(aborted ? hasel_SERVICE_FAILED : hasel_SERVICE_STOPPING);
    std::this_thread::sleep_for(std::chrono::milliseconds(300));  // let the peers see it
    nlohmann::json j = {{"mode", to_string(c.mode)}, {"ticks", ticks}, {"wall_s", wall},
                        {"cycles_per_s", wall > 0 ? static_cast<double>(ticks) / wall : 0.0},
                        {"sim_s", static_cast<double>(ticks) * c.period_s},
                        {"load_events", load_events}, {"seed", cfg.sensors.seed},
                        {"sim_steps", node.simulator().steps_taken()}};
    if (c.mode == Mode::kLockstep) {
      j["cycle_wall"] = cycle.summary();
    } else {
      j["adc_to_dac"] = cycle.summary();
      j["schedule_lateness"] = sched_stats.summary();
      j["deadline_misses"] = sched_stats.deadline_misses() + cycle.deadline_misses();
    }
    std::cerr << c.instance << ": exit (" << (aborted ? "signal" : "done") << ")\n";
    print_summary(c.instance, j);
    return aborted ? 1 : 0;
  });
}
