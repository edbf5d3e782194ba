// The amplifier_output service on DDS (see main.cpp for what it does and services/README.md for its
// configuration).
#include "amplifier_output_dds.hpp"

#include <deque>
#include <exception>
#include <iostream>
#include <map>
#include <optional>
#include <vector>

#include "amplifier_output_node.hpp"
#include "hasel/service/cycle_done.hpp"
#include "hasel/service/iio_config.hpp"
#include "hasel/service/log_line.hpp"
#include "hasel/service/runtime.hpp"

namespace hasel::services {

using namespace hasel::service;

namespace {
/// Real-time VoltageCommand samples kept per actuator until taken (see the reader below).
constexpr int32_t kCommandHistory = 8;
}  // namespace

int run_amplifier_output(const Options& opt, Signals& sig) {
  const Common c = load_common(opt, "amplifier_output");
  const Config& s = c.section;
  s.allow_only({"gain_V_per_V", "v_max_V", "dac_max_V", "slew_V_per_s", "ramp_down_V_per_s",
                "watchdog_periods", "stale_periods", "future_periods", "dac_deadline_periods",
                "authorised_writer", "auto_activate", "status_rate_Hz", "device", "actuators",
                "actuator_count"});
  const DeviceBackend device = device_backend(s);
  const size_t na = c.actuators.size();
  if (device == DeviceBackend::kIio && na > 1) {
    s.fail("device", "iio serves one actuator (this process has " + std::to_string(na) + ")");
  }
  std::optional<IioSettings> iio_cfg;
  if (device == DeviceBackend::kIio) iio_cfg = parse_iio(c.root);
  services::AmplifierOutputConfig cfg;
  cfg.period_ns = c.period_ns;
  cfg.gain_V_per_V = s.number("gain_V_per_V", cfg.gain_V_per_V, 1, 1e5);
  cfg.v_max_V = s.number("v_max_V", cfg.v_max_V, 0, 1e5);
  cfg.dac_max_V = s.number("dac_max_V", cfg.dac_max_V, 0, 10);
  cfg.slew_V_per_s = s.number("slew_V_per_s", cfg.slew_V_per_s, 1, 1e12);
  cfg.ramp_down_V_per_s = s.number("ramp_down_V_per_s", cfg.ramp_down_V_per_s, 1, 1e12);
  cfg.watchdog_periods =
      static_cast<int>(s.integer("watchdog_periods", cfg.watchdog_periods, 1, 100000));
  cfg.stale_periods = static_cast<int>(s.integer("stale_periods", cfg.stale_periods, 1, 100000));
  cfg.future_periods = static_cast<int>(s.integer("future_periods", cfg.future_periods, 0, 100000));
  cfg.dac_deadline_periods =
      static_cast<int>(s.integer("dac_deadline_periods", cfg.dac_deadline_periods, 1, 100000));
  // The USER_DATA the authorised VoltageCommand writer carries (the controller's); "" accepts
  // any writer (still pinned to one at a time).
  const std::string authorised_writer =
      s.string("authorised_writer", std::string(kControllerWriterRole));
  const bool auto_activate = s.boolean("auto_activate", true);
  const double status_rate = s.number("status_rate_Hz", 50, 0.1, 10000);
  std::deque<services::AmplifierOutputNode> nodes;
  for (uint32_t a : c.actuators) {
    cfg.actuator_id = a;
    nodes.emplace_back(cfg);
  }

  Shell sh(c, sig);
  // The run ends with the plant simulator in either mode: in real time it is the load of the
  // DAC commands (the rig has none on hardware, where the service runs until stopped) and the
  // exit below leaves the output at 0 V.
  sh.end_with_plant = true;
  auto& pp = sh.participant();
  dds::Topic<msg::VoltageCommand> cmd_t(pp);
  // Real time: best-effort, but not keep-last 1. The history is per instance (actuator), not
  // per writer, so with depth 1 any other writer's sample (a rogue's, rejected below) that
  // lands before the take displaces the controller's: measured on the open rig, a foreign
  // writer at 1 kHz starved the watchdog, the output fell and the re-approach took the stroke
  // to 3.6 mm and the output to 10 kV with every foreign command rejected. With a few samples
  // per instance the controller's command is still there to be found.
  dds::Qos cmd_qos = stream_qos<msg::VoltageCommand>(c.mode, c.partition);
  if (c.mode == Mode::kRealtime) cmd_qos.keep_last(kCommandHistory);
  dds::DataReader<msg::VoltageCommand> cmd_r(pp, cmd_t, cmd_qos);
  dds::Topic<msg::EStop> es_t(pp);
  dds::DataReader<msg::EStop> es_r(pp, es_t);
  dds::Topic<msg::DacCommand> dac_t(pp);
  dds::DataWriter<msg::DacCommand> dac_w(pp, dac_t,
                                         stream_qos<msg::DacCommand>(c.mode, c.partition));
  dds::Topic<msg::AmplifierStatus> st_t(pp);
  dds::DataWriter<msg::AmplifierStatus> st_w(pp, st_t);
  dds::Topic<msg::CycleDone> done_t(pp);
  std::unique_ptr<dds::DataWriter<msg::CycleDone>> done_w;
  sh.listen(cmd_r);
  sh.listen(es_r);
  std::unique_ptr<iio::SysfsDac> dac_port;
  if (device == DeviceBackend::kIio) {
    if (!wait_for_device(iio_cfg->dac, c.instance, c.startup_timeout_s, sig)) return 0;
    dac_port = std::make_unique<iio::SysfsDac>(iio_cfg->dac);
    dac_port->write(0.0);
    service::LogLine() << c.instance << ": iio DAC " << dac_port->channel().raw_path().string()
                       << " scale " << dac_port->channel().calibration().scale_mV << " mV ("
                       << dac_port->channel().calibration().scale_source << ")";
  } else {
    require_matched(dac_w, "DacCommand output", c.startup_timeout_s, sig);
  }
  if (c.mode == Mode::kLockstep) {
    done_w = std::make_unique<dds::DataWriter<msg::CycleDone>>(
        pp, done_t, stream_qos<msg::CycleDone>(c.mode, c.partition));
    require_matched(cmd_r, "VoltageCommand input", c.startup_timeout_s, sig);
    require_matched(*done_w, "CycleDone output", c.startup_timeout_s, sig);
  }
  // The first status (INACTIVE, 0 V), then RUNNING.
  // AmplifierStatus is decimated (status_rate_Hz) in real time: its seq counts the status
  // samples published per actuator, so the recorder's gap count is a real loss.
  std::vector<uint64_t> status_seq(na, 0);
  for (size_t i = 0; i < na; ++i) {
    auto st = nodes[i].step(c.mode == Mode::kLockstep ? 0 : realtime_ns()).status;
    st.seq = status_seq[i]++;
    st_w.write(st);
  }
  sh.set_running();
  if (auto_activate && c.mode == Mode::kRealtime) {
    for (auto& node : nodes) node.activate(realtime_ns());
  }
  PeriodicSchedule sched(c.period_ns);
  sched.start(monotonic_ns());
  LatencyStats sched_stats;
  const int64_t status_period = static_cast<int64_t>(1e9 / status_rate);
  // Per actuator (index into c.actuators).
  std::vector<int64_t> last_status(na, 0), last_out(na, 0);
  std::vector<int64_t> tripped_rt(na, 0);  // CLOCK_REALTIME of the latest watchdog trip
  std::vector<hasel_AmplifierState> last_state;
  for (const auto& node : nodes) last_state.push_back(node.state());
  CycleDoneTally done_tally(c.instance, c.actuator, na);  // lockstep
  uint64_t outputs = 0;
  // Status samples of a step are written at its end, after the DacCommands and the CycleDone
  // (which the plant is waiting for).
  std::vector<msg::AmplifierStatus> status_out;
  const auto publish = [&](size_t i, services::AmplifierOutputNode::Output o, int64_t now_m) {
    if (dac_port) o.dac.dac_V = dac_port->write(o.dac.dac_V);  // the hardware first
    dac_w.write(o.dac);
    ++outputs;
    last_out[i] = now_m;
    if (o.status.state == hasel_AMPLIFIER_WATCHDOG && last_state[i] != hasel_AMPLIFIER_WATCHDOG)
      tripped_rt[i] = realtime_ns();
    if (o.status.state != last_state[i] || now_m - last_status[i] >= status_period ||
        c.mode == Mode::kLockstep) {
      o.status.seq = status_seq[i]++;
      status_out.push_back(o.status);
      last_status[i] = now_m;
      if (o.status.state != last_state[i]) {
        service::LogLine() << instance_name(c.kind, c.actuators[i]) << ": "
                           << msg::amplifier_state_name(o.status.state) << ": "
                           << dds::get_string(o.status.reason);
      }
      last_state[i] = o.status.state;
    }
  };
  // One processing step: in the readers' listeners, and in the main thread after each wake-up
  // (the real-time period timer and the watchdog).
  std::map<dds_instance_handle_t, bool> writer_ok;  // VoltageCommand writers seen: authorised?
  const auto step = [&] {
    if (sig.take_usr1()) {
      for (auto& node : nodes) node.estop("SIGUSR1");
    }
    for (const auto& e : es_r.take()) {
      for (auto& node : nodes) node.on_estop(e);  // the node checks the actuator id
    }
    const auto samples = cmd_r.take_with_info();
    if (!samples.empty()) sh.input_seen();
    std::vector<char> touched(na, 0);  // real time: one output per actuator and take
    for (const auto& smp : samples) {
      if (!smp.info.valid_data) continue;
      const msg::VoltageCommand& cmd = smp.data;
      // The writer's identity: its publication handle, authorised if its USER_DATA names the
      // controller role (looked up once per writer).
      const dds_instance_handle_t ph = smp.info.publication_handle;
      auto known = writer_ok.find(ph);
      if (known == writer_ok.end()) {
        const auto ud = cmd_r.matched_publication_user_data(ph);
        const bool ok = authorised_writer.empty() || (ud && *ud == authorised_writer);
        known = writer_ok.emplace(ph, ok).first;
        if (!ok) {
          service::LogLine() << c.instance << ": VoltageCommand writer " << ph
                             << " is not the controller (user data '"
                             << (ud ? *ud : std::string("?")) << "'): its commands are rejected";
        }
      }
      const auto idx = index_of(c.actuators, cmd.actuator_id);
      if (!idx) continue;
      const size_t i = *idx;
      auto& node = nodes[i];
      const int64_t now = c.mode == Mode::kLockstep ? cmd.sample_time_ns : realtime_ns();
      if (c.mode == Mode::kLockstep && auto_activate && node.state() == hasel_AMPLIFIER_INACTIVE &&
          !node.estopped()) {
        node.activate(now);
      }
      node.on_command(cmd, now, services::CommandWriter{ph, known->second});
      if (c.mode == Mode::kRealtime) {
        touched[i] = 1;
        continue;
      }
      publish(i, node.step(now), monotonic_ns());
      const uint64_t tick = tick_of(cmd.sample_time_ns, c.period_ns);
      if (done_w) {  // once every actuator's DacCommand of this tick is out
        if (const auto d = done_tally.done(tick, cmd.sample_time_ns)) done_w->write(*d);
      }
    }
    if (c.mode == Mode::kRealtime) {
      for (size_t i = 0; i < na; ++i) {
        if (touched[i]) publish(i, nodes[i].step(realtime_ns()), monotonic_ns());
      }
      const int64_t now_m = monotonic_ns();
      if (now_m >= sched.next_deadline()) {
        sched.tick(now_m, &sched_stats);
        for (size_t i = 0; i < na; ++i) {
          if (now_m - last_out[i] >= c.period_ns) publish(i, nodes[i].step(realtime_ns()), now_m);
        }
      }
    }
    for (const auto& st : status_out) st_w.write(st);
    status_out.clear();
  };
  // A peer that died (the plant's heartbeat gone) or a failed step, the first one included
  // (dispatch() runs it), ends the loop too: the exit below still leaves the output at 0 V,
  // then the error is rethrown after the summary.
  std::optional<Shell::Dispatch> dispatch;
  std::exception_ptr ended_by;
  try {
    dispatch.emplace(sh.dispatch(step));
    for (;;) {
      int64_t next_deadline = 0;
      {
        auto lk = sh.lock();
        next_deadline = sched.next_deadline();
      }
      const bool go = c.mode == Mode::kLockstep ? sh.wait(std::chrono::milliseconds(50))
                                                : sh.wait_period(next_deadline);
      if (!go) break;
      sh.step();
      auto lk = sh.lock();
      if (c.mode == Mode::kLockstep) sh.check_inactivity("VoltageCommand");
    }
  } catch (...) {
    ended_by = std::current_exception();
  }
  dispatch.reset();  // listeners off: the exit path owns the nodes
  // Watchdogs in force now: how long before the run's end each tripped (negative: after it).
  // The health verdict forgives only a trip the run's own end caused (hasel/deploy/health.hpp).
  const int64_t end_rt = sh.end_time_ns != 0 ? sh.end_time_ns : realtime_ns();
  uint64_t watchdog_at_exit = 0;
  nlohmann::json at_exit_before_end = nlohmann::json::array();
  for (size_t i = 0; i < na; ++i) {
    if (nodes[i].state() != hasel_AMPLIFIER_WATCHDOG) continue;
    ++watchdog_at_exit;
    at_exit_before_end.push_back(tripped_rt[i] != 0 ? (end_rt - tripped_rt[i]) * 1e-9 : 1e9);
  }
  // Leave the hardware at 0 V.
  // (Realtime only: in lockstep the clock has stopped and the plant is gone.)
  for (auto& node : nodes) node.deactivate();
  if (dac_port) {
    try {
      dac_port->write(0.0);
    } catch (const std::exception& e) {
      service::LogLine() << c.instance << ": could not write 0 V at exit: " << e.what();
    }
  }
  if (c.mode == Mode::kRealtime) {
    for (size_t i = 0; i < na; ++i) {
      auto o = nodes[i].step(realtime_ns());
      o.status.seq = status_seq[i]++;
      try {
        dac_w.write(o.dac);
        st_w.write(o.status);
      } catch (...) {
      }
    }
  }
  uint64_t rejected = 0, trips = 0, rejected_writer = 0, rejected_time = 0, rejected_value = 0;
  bool estopped = false;
  for (const auto& node : nodes) {
    rejected += node.rejected();
    rejected_writer += node.rejected_writer();
    rejected_time += node.rejected_time();
    rejected_value += node.rejected_value();
    trips += node.watchdog_trips();
    estopped = estopped || node.estopped();
  }
  // One write: the services of a container share stderr.
  std::cerr << (c.instance + ": exit (" + sh.end_reason + ")\n");
  print_summary(c, {{"mode", to_string(c.mode)},
                    {"device", to_string(device)},
                    {"actuators", na},
                    {"outputs", outputs},
                    {"rejected", rejected},
                    {"rejected_writer", rejected_writer},
                    {"rejected_time", rejected_time},
                    {"rejected_value", rejected_value},
                    {"watchdog_trips", trips},
                    {"watchdog_at_exit", watchdog_at_exit},
                    {"watchdog_at_exit_before_end_s", at_exit_before_end},
                    {"estop", estopped},
                    {"schedule_lateness", sched_stats.summary()}});
  if (ended_by) std::rethrow_exception(ended_by);
  return sh.finish();
}

}  // namespace hasel::services
