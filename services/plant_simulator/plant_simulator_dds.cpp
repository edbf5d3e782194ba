// The plant_simulator service on DDS (see main.cpp for what it does and services/README.md for its
// configuration).
#include "plant_simulator_dds.hpp"

#include <time.h>

#include <algorithm>
#include <cmath>
#include <deque>
#include <iostream>
#include <set>

#include "hasel/control/config_files.hpp"
#include "hasel/service/calibration_config.hpp"
#include "hasel/service/iio_config.hpp"
#include "hasel/service/log_line.hpp"
#include "hasel/service/runtime.hpp"
#include "plant_simulator_node.hpp"

namespace hasel::services {

using namespace hasel::service;

int run_plant_simulator(const Options& opt, Signals& sig) {
  Common c = load_common(opt, "plant_simulator");
  const Config& s = c.section;
  s.allow_only({"scenario", "duration_s", "seed", "peers", "wait_for", "hardware", "adc_bits",
                "adc_range_V", "laser_dropouts", "device", "shadow_of", "actuators",
                "actuator_count", "rtol", "dac_deadline_periods", "integrator"});
  const DeviceBackend device = device_backend(s, /*allow_shadow=*/true);
  const size_t na = c.actuators.size();
  if (device != DeviceBackend::kDds && na > 1) {
    s.fail("device", std::string(to_string(device)) + " serves one actuator (this process has " +
                         std::to_string(na) + ")");
  }
  std::optional<IioSettings> iio_cfg;
  if (device == DeviceBackend::kIio) iio_cfg = parse_iio(c.root);
  std::string shadow_of;
  if (device == DeviceBackend::kShadow) {
    shadow_of = s.string("shadow_of", "sim");
    if (shadow_of == c.partition) {
      s.fail("shadow_of", "the rig's partition \"" + shadow_of +
                              "\" is this deployment's partition too: a "
                              "shadow must publish elsewhere (set partition, e.g. \"shadow\")");
    }
    c.instance = "plant_simulator-shadow-" + std::to_string(c.actuator);
  } else if (s.has("shadow_of")) {
    s.fail("shadow_of", "only with \"device\": \"shadow\"");
  }
  const std::string scen = s.has("scenario") ? s.path("scenario") : c.root.path("scenario");
  const auto sf = control::load_scenario_file(scen);
  services::PlantSimulatorConfig cfg;
  cfg.actuator_id = c.actuator;
  cfg.plant = sf.config.plant;
  // The model's CVODE tolerance: the scenario's (plant.rtol, 1e-6 by default) unless this
  // section says otherwise; the deploy/services files ask for 1e-4 (see services/README.md).
  if (s.has("rtol")) cfg.plant.rtol = s.number("rtol", 1e-6, 1e-12, 1e-3);
  // The DAC's deadline (0: it holds the last command, as a bare DAC does).
  cfg.dac_deadline_periods =
      static_cast<int>(s.integer("dac_deadline_periods", cfg.dac_deadline_periods, 0, 100000));
  // The plant's integrator: "rodas4" (default, with sim::plant_tick_options: ~20x cheaper per
  // tick than CVODE at rtol 1e-6, docs/simulator.md) or "cvode" (the reference, at rtol above).
  if (s.has("integrator")) {
    try {
      cfg.integrator = sim::parse_integrator(s.string("integrator"));
    } catch (const std::invalid_argument& e) {
      s.fail("integrator", e.what());
    }
  }
  cfg.sensors = sf.config.sensors;
  cfg.amplifier = sf.config.amplifier;
  cfg.start_m = sf.config.start_m;
  cfg.period_ns = c.period_ns;
  if (s.has("seed"))
    cfg.sensors.seed = static_cast<unsigned>(s.integer("seed", 1, 0, 4294967295LL));
  if (opt.seed) cfg.sensors.seed = static_cast<unsigned>(*opt.seed);
  cfg.hardware = service::parse_calibration(s.has("hardware") ? s.section("hardware")
                                                              : c.root.section("calibration"));
  cfg.adc_bits = static_cast<int>(s.integer("adc_bits", 16, 8, 24));
  cfg.adc_range_V = s.number("adc_range_V", 10.0, 1.0, 100.0);
  if (s.has("laser_dropouts")) {
    const auto& arr = s.raw().at("laser_dropouts");
    if (!arr.is_array()) s.fail("laser_dropouts", "expected an array");
    for (size_t i = 0; i < arr.size(); ++i) {
      Config e(arr[i], c.root.file(), s.key_name("laser_dropouts[" + std::to_string(i) + "]"), ".");
      cfg.laser_dropouts.push_back(
          {e.number("t_s", std::nullopt, 0, 1e6), e.number("duration_s", std::nullopt, 0, 1e6)});
    }
  }
  double duration =
      sf.config.duration_s > 0 ? sf.config.duration_s : sf.config.reference.duration_s();
  if (c.root.has("duration_s")) duration = c.root.number("duration_s", 0.0, 0.0, 1e6);
  if (s.has("duration_s")) duration = s.number("duration_s", 0.0, 0.0, 1e6);
  const uint64_t n = static_cast<uint64_t>(std::floor(duration / c.period_s + 1e-9));
  std::vector<std::string> peers;
  for (const auto& k :
       s.strings("peers", std::vector<std::string>{"reference_generator", "sensor_acquisition",
                                                   "controller", "amplifier_output"})) {
    // Each peer kind's actuators from the same file (its section, the top level, --actuator).
    const auto theirs = actuators_of(c.root, k, c.cli_actuator);
    if (c.mode == Mode::kLockstep && device != DeviceBackend::kShadow && theirs != c.actuators) {
      s.fail("peers", k + " serves " + instance_name("actuators", theirs) +
                          " but the plant serves " + instance_name("actuators", c.actuators) +
                          ": in lockstep every peer process serves the plant's actuators");
    }
    peers.push_back(instance_name(k, theirs));
  }
  std::vector<std::string> wait_for = peers;
  for (const auto& w : s.strings("wait_for", std::vector<std::string>{})) wait_for.push_back(w);
  if (device == DeviceBackend::kShadow) peers.clear();  // it follows; nobody answers it
  if (device == DeviceBackend::kShadow)
    wait_for = s.strings("wait_for", std::vector<std::string>{});
  for (const auto& w : opt.wait_for) wait_for.push_back(w);  // --wait-for (the recorder)
  std::deque<services::PlantSimulatorNode> nodes;            // deque: nodes are not moved
  const unsigned seed0 = cfg.sensors.seed;
  for (size_t i = 0; i < na; ++i) {
    cfg.actuator_id = c.actuators[i];
    cfg.sensors.seed = seed0 + static_cast<unsigned>(i);  // the first actuator: the given seed
    nodes.emplace_back(cfg);
  }
  cfg.sensors.seed = seed0;
  auto& node = nodes.front();  // the single-actuator paths (iio, shadow)
  // iio: the emulated converters. The ADC's code is the plant's ADC model (adc_bits over
  // +-adc_range_V, so raw codes carry exactly the quantised volts); the DAC's scale is the
  // configured one or max_raw + 1 codes over 10 V.
  std::unique_ptr<iio::FakeAdc> fake_adc;
  std::unique_ptr<iio::FakeDac> fake_dac;
  if (device == DeviceBackend::kIio) {
    const double adc_scale_mV = 2.0 * cfg.adc_range_V * 1e3 / std::ldexp(1.0, cfg.adc_bits);
    fake_adc = std::make_unique<iio::FakeAdc>(
        iio_cfg->adc.device,
        std::vector<int>{iio_cfg->adc.laser.channel, iio_cfg->adc.current.channel,
                         iio_cfg->adc.voltage.channel},
        adc_scale_mV);
    const double dac_scale_mV =
        iio_cfg->dac.channel.scale_mV.value_or(1e4 / static_cast<double>(iio_cfg->dac.max_raw + 1));
    fake_dac = std::make_unique<iio::FakeDac>(iio_cfg->dac.device, iio_cfg->dac.channel.channel,
                                              dac_scale_mV);
    service::LogLine() << c.instance << ": emulating IIO ADC " << iio_cfg->adc.device.string()
                       << " and DAC " << iio_cfg->dac.device.string() << " (root from "
                       << iio_cfg->root_source << ")";
  }
  // The DAC code the amplifier service wrote, as a DacCommand (iio).
  const auto dac_from_file = [&](int64_t stamp) {
    msg::DacCommand d{};
    d.sample_time_ns = d.source_time_ns = stamp;
    d.actuator_id = c.actuator;
    d.dac_V = fake_dac->get_V();
    return d;
  };

  Shell sh(c, sig);
  sh.end_with_plant = device == DeviceBackend::kShadow;  // a shadow ends with the rig's plant
  auto& pp = sh.participant();
  // Device topics: in this deployment's partition, except a shadow's input (the rig's).
  dds::Topic<msg::AdcFrame> adc_t(pp);
  std::unique_ptr<dds::DataWriter<msg::AdcFrame>> adc_w;
  if (device != DeviceBackend::kIio) {
    adc_w = std::make_unique<dds::DataWriter<msg::AdcFrame>>(
        pp, adc_t, stream_qos<msg::AdcFrame>(c.mode, c.partition));
  }
  dds::Topic<msg::SimTruth> truth_t(pp);
  dds::DataWriter<msg::SimTruth> truth_w(pp, truth_t,
                                         stream_qos<msg::SimTruth>(c.mode, c.partition));
  dds::Topic<msg::LoadEvent> load_t(pp);
  dds::DataWriter<msg::LoadEvent> load_w(pp, load_t);
  dds::Topic<msg::DacCommand> dac_t(pp);
  std::unique_ptr<dds::DataReader<msg::DacCommand>> dac_r;
  if (device != DeviceBackend::kIio) {
    const std::string& in_part = device == DeviceBackend::kShadow ? shadow_of : c.partition;
    dac_r = std::make_unique<dds::DataReader<msg::DacCommand>>(
        pp, dac_t, stream_qos<msg::DacCommand>(c.mode, in_part));
    if (device == DeviceBackend::kShadow || c.mode == Mode::kRealtime)
      sh.attach(*dac_r);  // lockstep: listen(), below
  }
  dds::Topic<msg::ClockTick> tick_t(pp);
  dds::Topic<msg::CycleDone> done_t(pp);
  std::unique_ptr<dds::DataWriter<msg::ClockTick>> tick_w;
  std::unique_ptr<dds::DataReader<msg::CycleDone>> done_r;
  if (c.mode == Mode::kLockstep && device != DeviceBackend::kShadow) {
    tick_w = std::make_unique<dds::DataWriter<msg::ClockTick>>(
        pp, tick_t, stream_qos<msg::ClockTick>(c.mode, c.partition));
    done_r = std::make_unique<dds::DataReader<msg::CycleDone>>(
        pp, done_t, stream_qos<msg::CycleDone>(c.mode, c.partition));
    require_matched(*tick_w, "ClockTick output", c.startup_timeout_s, sig);
    require_matched(*done_r, "CycleDone input", c.startup_timeout_s, sig);
    if (dac_r) require_matched(*dac_r, "DacCommand input", c.startup_timeout_s, sig);
  }
  if (device == DeviceBackend::kShadow)
    require_matched(*dac_r, "DacCommand input (rig)", c.startup_timeout_s, sig);
  if (adc_w && device == DeviceBackend::kDds)
    require_matched(*adc_w, "AdcFrame output", c.startup_timeout_s, sig);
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
  // A peer is RUNNING once ITS side of each match is there; the other side (our writer seeing
  // its reader) may lag, and a writer already matched with someone else's reader (a second
  // rig's, the recorder's, a test's) would pass require_matched and drop sample 0 for it
  // (volatile durability). Let discovery settle before tick 0; sample times are unaffected.
  // In real time too: the recorder's readers of every service's streams (Measurement,
  // VoltageCommand, ...) are matched by then, so its recording begins at sample 0 of each.
  if (device != DeviceBackend::kShadow) {
    const int64_t settle_end = monotonic_ns() + 250'000'000;
    while (monotonic_ns() < settle_end) {
      if (!sh.wait(std::chrono::milliseconds(10))) return 0;
    }
  }
  // Real time: the run's t = 0 is now, on the wall clock; a reference generator that restarts
  // mid-run resumes from it (the heartbeat carries it).
  if (c.mode == Mode::kRealtime && device != DeviceBackend::kShadow) {
    sh.heartbeat().set_run_start(realtime_ns());
  }
  sh.set_running();
  service::LogLine() << c.instance << ": " << to_string(c.mode) << " run of " << n + 1
                     << " ticks, seed " << cfg.sensors.seed << (na > 1 ? "+i" : "") << ", " << na
                     << " actuator(s), integrator " << sim::to_string(cfg.integrator)
                     << (cfg.integrator == sim::Integrator::kCvode
                             ? ", rtol " + std::to_string(cfg.plant.rtol)
                             : std::string())
                     << ", device " << to_string(device)
                     << (device == DeviceBackend::kShadow ? " of partition " + shadow_of
                                                          : std::string());
  LatencyStats cycle;  // lockstep: wall time per cycle; realtime: ADC -> DAC loop latency
  LatencyStats sched_stats;
  uint64_t ticks = 0, load_events = 0;
  // Tick k of every actuator: load events per actuator, one ClockTick, the AdcFrames, then
  // the SimTruths (nobody in the loop waits for them).
  std::vector<services::PlantSimulatorNode::Output> outs(na);
  LatencyStats compute;  // CPU time of the plant models per tick (CVODE, sensors, ADC)
  const auto step_all = [&](uint64_t k, int64_t stamp) {
    const int64_t t0 = monotonic_ns();
    for (size_t i = 0; i < na; ++i) outs[i] = nodes[i].step(k, stamp);
    compute.add(monotonic_ns() - t0);
    return outs;
  };
  const auto publish = [&](const std::vector<services::PlantSimulatorNode::Output>& os, uint64_t k,
                           int64_t stamp) {
    for (const auto& o : os) {
      for (const auto& e : o.load_events) {
        if (device != DeviceBackend::kShadow) load_w.write(e);  // the rig's own events only
        ++load_events;
      }
      if (fake_adc) {  // the frame is in the files before anyone hears of tick k
        fake_adc->set_V(iio_cfg->adc.laser.channel, o.adc.laser_V);
        fake_adc->set_V(iio_cfg->adc.current.channel, o.adc.current_monitor_V);
        fake_adc->set_V(iio_cfg->adc.voltage.channel, o.adc.voltage_monitor_V);
      }
    }
    if (tick_w) {
      msg::ClockTick t{};
      t.seq = k;
      t.sample_time_ns = t.source_time_ns = stamp;
      t.tick = k;
      t.dt_ns = c.period_ns;
      tick_w->write(t);
    }
    if (adc_w) {
      for (const auto& o : os) adc_w->write(o.adc);
    }
    for (const auto& o : os) truth_w.write(o.truth);  // off the loop's critical path: last
  };
  const int64_t wall0 = monotonic_ns();
  bool aborted = false;
  if (device == DeviceBackend::kShadow && c.mode == Mode::kLockstep) {
    // Tick k of the rig is DacCommand k: step to t_k with DAC k-1, then latch DAC k. Ends
    // after n ticks, or when the rig's plant has ended and every command is in.
    uint64_t next = 0;
    bool rig_ended = false;
    while (next <= n && !rig_ended) {
      rig_ended = !sh.wait(std::chrono::milliseconds(50));
      if (sig.stop_requested()) {
        aborted = true;
        break;
      }
      const auto dacs = dac_r->take();
      if (!dacs.empty()) sh.input_seen();
      for (const auto& d : dacs) {
        if (d.actuator_id != c.actuator) continue;
        const uint64_t k = tick_of(d.sample_time_ns, c.period_ns);
        for (; next <= k && next <= n; ++next) {
          const int64_t tk = static_cast<int64_t>(next) * c.period_ns;
          publish(step_all(next, tk), next, tk);
          ++ticks;
        }
        node.on_dac(d);
      }
      if (!rig_ended) sh.check_inactivity("DacCommand of partition " + shadow_of);
    }
  } else if (c.mode == Mode::kLockstep) {
    // Tick k: publish, then collect DacCommand k of every actuator and CycleDone k of every
    // peer; the tick that completes them starts tick k+1 at once. The collecting step runs
    // in the DacCommand and CycleDone listeners (Shell::listen) and in this thread after
    // each wake-up; this thread also watches for a silent peer and for the end.
    uint64_t k = 0;
    int64_t tk = 0, c0 = 0, last_progress = 0;
    std::set<std::string> done;
    std::vector<char> have(na, 0);
    size_t n_have = 0;
    bool finished = false;
    const auto start_tick = [&](uint64_t kk) {
      k = kk;
      tk = static_cast<int64_t>(k) * c.period_ns;
      c0 = last_progress = monotonic_ns();
      done.clear();
      std::fill(have.begin(), have.end(),
                device == DeviceBackend::kIio);  // iio: the file, read at the end
      n_have = device == DeviceBackend::kIio ? na : 0;
      publish(step_all(k, tk), k, tk);
    };
    const auto collect = [&] {
      if (finished) return;
      for (const auto& d : dac_r ? dac_r->take() : std::vector<msg::DacCommand>{}) {
        const auto i = index_of(c.actuators, d.actuator_id);
        if (i && d.sample_time_ns == tk) {
          nodes[*i].on_dac(d);
          if (!have[*i]) ++n_have;
          have[*i] = 1;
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
      if (!(n_have == na && done.size() >= peers.size())) return;
      if (fake_dac) node.on_dac(dac_from_file(tk));  // written before CycleDone k
      ++ticks;
      cycle.add(monotonic_ns() - c0);
      if (k == n) {
        finished = true;
        sh.wake();
        return;
      }
      start_tick(k + 1);
    };
    // In a container the plant, the clock master, waits in its own thread: a tick's writes
    // then run every component's step on it, through their listeners (Shell::listen), and its
    // main loop still sees the stop signal and the timeouts between ticks. As a process of
    // its own it steps in its listeners, on the thread that received the last input.
    if (sig.is_component()) {
      if (dac_r) sh.attach(*dac_r);
      sh.attach(*done_r);
    } else {
      if (dac_r) sh.listen(*dac_r);
      sh.listen(*done_r);
    }
    {
      auto lk = sh.lock();
      start_tick(0);
    }
    auto dispatch = sh.dispatch(collect);
    for (;;) {
      if (!sh.wait(std::chrono::milliseconds(50))) {
        aborted = true;
        break;
      }
      sh.step();
      auto lk = sh.lock();
      if (finished) break;
      if (monotonic_ns() - last_progress > static_cast<int64_t>(c.peer_timeout_s * 1e9)) {
        std::string m;
        for (size_t i = 0; i < na; ++i) {
          if (!have[i]) m += " DacCommand(actuator " + std::to_string(c.actuators[i]) + ")";
        }
        for (const auto& p : peers) {
          if (!done.count(p)) m += " " + p;
        }
        throw PeerTimeout("tick " + std::to_string(k) + ": nothing from" + m +
                          " for peer_timeout_s = " + std::to_string(c.peer_timeout_s) +
                          " s (peer dead?)");
      }
    }
  } else {
    if (device == DeviceBackend::kShadow) {
      // Start with the rig's plant (its t = 0).
      const std::string rig_plant = instance_name("plant_simulator", c.actuator);
      while (!sh.peers().running(rig_plant)) {
        if (!sh.wait(std::chrono::milliseconds(5))) break;
        sh.check_inactivity("RUNNING " + rig_plant);
      }
      sh.input_seen();
    }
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
      if (fake_dac) node.on_dac(dac_from_file(realtime_ns()));
      for (const auto& d : dac_r ? dac_r->take() : std::vector<msg::DacCommand>{}) {
        const auto i = index_of(c.actuators, d.actuator_id);
        if (!i) continue;
        nodes[*i].on_dac(d);
        // ADC frame -> DAC output (amplifier's clock): must fit in one period.
        if (device == DeviceBackend::kDds)
          cycle.add(d.sample_time_ns - d.source_time_ns, c.period_ns);
      }
      if (device == DeviceBackend::kShadow) {
        sh.peers().poll();
        if (sh.peers().ended(instance_name("plant_simulator", c.actuator))) break;
      }
      const int64_t stamp = realtime_ns();
      publish(step_all(k, stamp), k, stamp);
      ++ticks;
    }
  }
  const double wall = static_cast<double>(monotonic_ns() - wall0) * 1e-9;
  sh.heartbeat().set_state(aborted ? hasel_SERVICE_FAILED : hasel_SERVICE_STOPPING);
  std::this_thread::sleep_for(std::chrono::milliseconds(300));  // let the peers see it
  uint64_t sim_steps = 0;
  for (const auto& x : nodes) sim_steps += x.simulator().steps_taken();
  nlohmann::json j = {{"mode", to_string(c.mode)},
                      {"device", to_string(device)},
                      {"ticks", ticks},
                      {"wall_s", wall},
                      {"cycles_per_s", wall > 0 ? static_cast<double>(ticks) / wall : 0.0},
                      {"sim_s", static_cast<double>(ticks) * c.period_s},
                      {"load_events", load_events},
                      {"seed", cfg.sensors.seed},
                      {"sim_steps", sim_steps},
                      {"rtol", cfg.plant.rtol},
                      {"integrator", sim::to_string(cfg.integrator)},
                      {"actuators", na},
                      {"step_compute", compute.summary()}};
  if (c.mode == Mode::kLockstep) {
    j["cycle_wall"] = cycle.summary();
  } else {
    j["adc_to_dac"] = cycle.summary();
    j["schedule_lateness"] = sched_stats.summary();
    j["deadline_misses"] = sched_stats.deadline_misses() + cycle.deadline_misses();
  }
  // One write: the services of a container share stderr.
  std::cerr << (c.instance + ": exit (" + (aborted ? "signal" : "done") + ")\n");
  uint64_t dac_trips = 0;
  for (const auto& x : nodes) dac_trips += x.dac_deadline_trips();
  j["dac_deadline_trips"] = dac_trips;
  print_summary(c, j);
  return aborted ? 1 : 0;
}

}  // namespace hasel::services
