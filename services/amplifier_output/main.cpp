// amplifier_output service: hasel/eng/voltage_command -> hasel/dev/dac_command, with limits,
// slew limit, stale/non-finite rejection, watchdog, latched e-stop (hasel/sys/estop or
// SIGUSR1) and lifecycle; status on hasel/eng/amplifier_status.
// lockstep: one DacCommand per VoltageCommand (+ CycleDone). realtime: one per command, and one
// per period when no command came (so the watchdog ramp reaches the DAC).
#include <iostream>

#include "amplifier_output_node.hpp"
#include "hasel/service/runtime.hpp"

using namespace hasel;
using namespace hasel::service;

int main(int argc, char** argv) {
  Signals& sig = Signals::install();
  const auto opt = parse_args(argc, argv, "amplifier_output",
                              "VoltageCommand -> DacCommand with limits, watchdog and e-stop.");
  if (!opt) return 0;
  return run_main("amplifier_output", [&] {
    const Common c = load_common(*opt, "amplifier_output");
    const Config& s = c.section;
    s.allow_only({"gain_V_per_V", "v_max_V", "dac_max_V", "slew_V_per_s", "ramp_down_V_per_s",
                  "watchdog_periods", "stale_periods", "auto_activate", "status_rate_Hz"});
    services::AmplifierOutputConfig cfg;
    cfg.actuator_id = c.actuator;
    cfg.period_ns = c.period_ns;
    cfg.gain_V_per_V = s.number("gain_V_per_V", cfg.gain_V_per_V, 1, 1e5);
    cfg.v_max_V = s.number("v_max_V", cfg.v_max_V, 0, 1e5);
    cfg.dac_max_V = s.number("dac_max_V", cfg.dac_max_V, 0, 10);
    cfg.slew_V_per_s = s.number("slew_V_per_s", cfg.slew_V_per_s, 1, 1e12);
    cfg.ramp_down_V_per_s = s.number("ramp_down_V_per_s", cfg.ramp_down_V_per_s, 1, 1e12);
    cfg.watchdog_periods = static_cast<int>(s.integer("watchdog_periods", cfg.watchdog_periods, 1, 100000));
    cfg.stale_periods = static_cast<int>(s.integer("stale_periods", cfg.stale_periods, 1, 100000));
    const bool auto_activate = s.boolean("auto_activate", true);
    const double status_rate = s.number("status_rate_Hz", 50, 0.1, 10000);
    services::AmplifierOutputNode node(cfg);

    Shell sh(c, sig);
    sh.end_with_plant = c.mode == Mode::kLockstep;  // realtime: keep guarding the output
    auto& pp = sh.participant();
    dds::Topic<msg::VoltageCommand> cmd_t(pp);
    dds::DataReader<msg::VoltageCommand> cmd_r(pp, cmd_t, stream_qos<msg::VoltageCommand>(c.mode, c.partition));
    dds::Topic<msg::EStop> es_t(pp);
    dds::DataReader<msg::EStop> es_r(pp, es_t);
    dds::Topic<msg::DacCommand> dac_t(pp);
    dds::DataWriter<msg::DacCommand> dac_w(pp, dac_t, stream_qos<msg::DacCommand>(c.mode, c.partition));
    dds::Topic<msg::AmplifierStatus> st_t(pp);
    dds::DataWriter<msg::AmplifierStatus> st_w(pp, st_t);
    dds::Topic<msg::CycleDone> done_t(pp);
    std::unique_ptr<dds::DataWriter<msg::CycleDone>> done_w;
    sh.attach(cmd_r);
    sh.attach(es_r);
    require_matched(dac_w, "DacCommand output", c.startup_timeout_s, sig);
    if (c.mode == Mode::kLockstep) {
      done_w = std::make_unique<dds::DataWriter<msg::CycleDone>>(
          pp, done_t, stream_qos<msg::CycleDone>(c.mode, c.partition));
      require_matched(cmd_r, "VoltageCommand input", c.startup_timeout_s, sig);
      require_matched(*done_w, "CycleDone output", c.startup_timeout_s, sig);
    }
    // The first status (INACTIVE, 0 V), then RUNNING.
    st_w.write(node.step(c.mode == Mode::kLockstep ? 0 : realtime_ns()).status);
    sh.set_running();
    if (auto_activate && c.mode == Mode::kRealtime) node.activate(realtime_ns());
    PeriodicSchedule sched(c.period_ns);
    sched.start(monotonic_ns());
    LatencyStats sched_stats;
    const int64_t status_period = static_cast<int64_t>(1e9 / status_rate);
    int64_t last_status = 0, last_out = 0;
    hasel_AmplifierState last_state = node.state();
    uint64_t done_seq = 0, outputs = 0;
    const auto publish = [&](const services::AmplifierOutputNode::Output& o, int64_t now_m) {
      dac_w.write(o.dac);
      ++outputs;
      last_out = now_m;
      if (o.status.state != last_state || now_m - last_status >= status_period ||
          c.mode == Mode::kLockstep) {
        st_w.write(o.status);
        last_status = now_m;
        if (o.status.state != last_state) {
          std::cerr << c.instance << ": " << (o.status.state == hasel_AMPLIFIER_ACTIVE ? "ACTIVE"
                                              : o.status.state == hasel_AMPLIFIER_WATCHDOG ? "WATCHDOG"
                                              : o.status.state == hasel_AMPLIFIER_ESTOP ? "ESTOP"
                                                                                        : "INACTIVE")
                    << ": " << dds::get_string(o.status.reason) << "\n";
        }
        last_state = o.status.state;
      }
    };
    for (;;) {
      const auto timeout = c.mode == Mode::kLockstep
                               ? std::chrono::nanoseconds(std::chrono::milliseconds(50))
                               : std::chrono::nanoseconds(std::max<int64_t>(0, sched.next_deadline() - monotonic_ns()));
      if (!sh.wait(timeout)) break;
      if (sig.take_usr1()) node.estop("SIGUSR1");
      for (const auto& e : es_r.take()) node.on_estop(e);
      const auto cmds = cmd_r.take();
      if (!cmds.empty()) sh.input_seen();
      for (const auto& cmd : cmds) {
        if (cmd.actuator_id != c.actuator) continue;
        const int64_t now = c.mode == Mode::kLockstep ? cmd.sample_time_ns : realtime_ns();
        if (c.mode == Mode::kLockstep && auto_activate && node.state() == hasel_AMPLIFIER_INACTIVE &&
            !node.estopped()) {
          node.activate(now);
        }
        node.on_command(cmd, now);
        publish(node.step(now), monotonic_ns());
        if (done_w) {
          msg::CycleDone d{};
          d.seq = done_seq++;
          d.sample_time_ns = d.source_time_ns = cmd.sample_time_ns;
          dds::set_string(d.service, c.instance);
          d.actuator_id = c.actuator;
          d.tick = tick_of(cmd.sample_time_ns, c.period_ns);
          done_w->write(d);
        }
      }
      if (c.mode == Mode::kRealtime) {
        const int64_t now_m = monotonic_ns();
        if (now_m >= sched.next_deadline()) {
          sched.tick(now_m, &sched_stats);
          if (now_m - last_out >= c.period_ns) publish(node.step(realtime_ns()), now_m);
        }
      } else {
        sh.check_inactivity("VoltageCommand");
      }
    }
    // Leave the hardware at 0 V.
    // (Realtime only: in lockstep the clock has stopped and the plant is gone.)
    node.deactivate();
    if (c.mode == Mode::kRealtime) {
      const auto o = node.step(realtime_ns());
      try {
        dac_w.write(o.dac);
        st_w.write(o.status);
      } catch (...) {
      }
    }
    std::cerr << c.instance << ": exit (" << sh.end_reason << ")\n";
    print_summary(c.instance, {{"mode", to_string(c.mode)}, {"outputs", outputs},
                               {"rejected", node.rejected()}, {"watchdog_trips", node.watchdog_trips()},
                               {"estop", node.estopped()}, {"schedule_lateness", sched_stats.summary()}});
    return 0;
  });
}
