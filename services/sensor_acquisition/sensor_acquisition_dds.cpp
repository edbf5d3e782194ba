// The sensor_acquisition service on DDS (see main.cpp for what it does and services/README.md for
// its configuration).
#include "sensor_acquisition_dds.hpp"

#include <deque>
#include <iostream>
#include <vector>

#include "hasel/control/config_files.hpp"
#include "hasel/model/model_file.hpp"
#include "hasel/service/calibration_config.hpp"
#include "hasel/service/cycle_done.hpp"
#include "hasel/service/iio_config.hpp"
#include "hasel/service/log_line.hpp"
#include "hasel/service/runtime.hpp"
#include "sensor_acquisition_node.hpp"

namespace hasel::services {

using namespace hasel::service;

int run_sensor_acquisition(const Options& opt, Signals& sig) {
  const Common c = load_common(opt, "sensor_acquisition");
  c.section.allow_only({"detection", "controller_file", "device", "actuators", "actuator_count"});
  const DeviceBackend device = device_backend(c.section);
  const size_t na = c.actuators.size();
  if (device == DeviceBackend::kIio && na > 1) {
    c.section.fail("device",
                   "iio serves one actuator (this process has " + std::to_string(na) + ")");
  }
  std::optional<IioSettings> iio_cfg;
  if (device == DeviceBackend::kIio) iio_cfg = parse_iio(c.root);
  services::SensorAcquisitionConfig cfg;
  cfg.actuator_id = c.actuator;
  cfg.calibration = service::parse_calibration(c.root.section("calibration"));
  const Config d = c.section.section("detection");
  d.allow_only(
      {"laser_min_V", "laser_max_V", "adc_rail_V", "outlier_jump_m", "outlier_accept_after"});
  cfg.detection.laser_min_V = d.number("laser_min_V", cfg.detection.laser_min_V, -10, 10);
  cfg.detection.laser_max_V = d.number("laser_max_V", cfg.detection.laser_max_V, -10, 10);
  cfg.detection.adc_rail_V = d.number("adc_rail_V", cfg.detection.adc_rail_V, 0.1, 100);
  cfg.detection.outlier_jump_m = d.number("outlier_jump_m", cfg.detection.outlier_jump_m, 1e-9, 1);
  cfg.detection.outlier_accept_after = static_cast<int>(
      d.integer("outlier_accept_after", cfg.detection.outlier_accept_after, 0, 100000));
  const std::string ctl_path = c.section.has("controller_file") ? c.section.path("controller_file")
                                                                : c.root.path("controller_file");
  const auto cf = control::load_controller_file(ctl_path);
  cfg.estimator = cf.estimator;
  cfg.nominal_mass_kg = cf.controller.nominal_mass_kg;
  cfg.model = service::controller_model(c.root);
  if (c.root.has("scenario"))
    cfg.start_m = control::load_scenario_file(c.root.path("scenario")).config.start_m;
  std::deque<services::SensorAcquisitionNode> nodes;  // deque: nodes are not moved
  for (uint32_t a : c.actuators) {
    cfg.actuator_id = a;
    nodes.emplace_back(cfg);
  }

  Shell sh(c, sig);
  auto& pp = sh.participant();
  dds::Topic<msg::AdcFrame> adc_t(pp);
  dds::Topic<msg::VoltageCommand> cmd_t(pp);
  dds::DataReader<msg::VoltageCommand> cmd_r(pp, cmd_t,
                                             stream_qos<msg::VoltageCommand>(c.mode, c.partition));
  dds::Topic<msg::Measurement> meas_t(pp);
  dds::DataWriter<msg::Measurement> meas_w(pp, meas_t,
                                           stream_qos<msg::Measurement>(c.mode, c.partition));
  dds::Topic<msg::CycleDone> done_t(pp);
  dds::Topic<msg::ClockTick> tick_t(pp);
  std::unique_ptr<dds::DataWriter<msg::CycleDone>> done_w;
  std::unique_ptr<dds::DataReader<msg::AdcFrame>> adc_r;    // dds backend
  std::unique_ptr<dds::DataWriter<msg::AdcFrame>> adc_w;    // iio backend: mirror
  std::unique_ptr<dds::DataReader<msg::ClockTick>> tick_r;  // iio backend, lockstep
  std::unique_ptr<iio::SysfsAdc> adc_port;
  if (device == DeviceBackend::kDds) {
    adc_r = std::make_unique<dds::DataReader<msg::AdcFrame>>(
        pp, adc_t, stream_qos<msg::AdcFrame>(c.mode, c.partition));
    sh.listen(*adc_r);
  } else {
    adc_w = std::make_unique<dds::DataWriter<msg::AdcFrame>>(
        pp, adc_t, stream_qos<msg::AdcFrame>(c.mode, c.partition));
    if (!wait_for_device(iio_cfg->adc, c.instance, c.startup_timeout_s, sig)) return 0;
    adc_port = std::make_unique<iio::SysfsAdc>(iio_cfg->adc);
    service::LogLine() << c.instance << ": iio ADC " << iio_cfg->adc.device.string()
                       << " (root from " << iio_cfg->root_source << "): laser in_voltage"
                       << adc_port->laser().channel() << " scale "
                       << adc_port->laser().calibration().scale_mV << " mV ("
                       << adc_port->laser().calibration().scale_source << ")";
    if (c.mode == Mode::kLockstep) {
      tick_r = std::make_unique<dds::DataReader<msg::ClockTick>>(
          pp, tick_t, stream_qos<msg::ClockTick>(c.mode, c.partition));
      sh.listen(*tick_r);
    }
  }
  sh.listen(cmd_r);
  if (adc_r) require_matched(*adc_r, "AdcFrame input", c.startup_timeout_s, sig);
  if (tick_r) require_matched(*tick_r, "ClockTick input", c.startup_timeout_s, sig);
  require_matched(meas_w, "Measurement output", c.startup_timeout_s, sig);
  if (c.mode == Mode::kLockstep) {
    done_w = std::make_unique<dds::DataWriter<msg::CycleDone>>(
        pp, done_t, stream_qos<msg::CycleDone>(c.mode, c.partition));
    require_matched(cmd_r, "VoltageCommand input", c.startup_timeout_s, sig);
    require_matched(*done_w, "CycleDone output", c.startup_timeout_s, sig);
  }
  sh.set_running();
  LatencyStats stats;
  std::vector<std::deque<msg::AdcFrame>> pending(na);  // per actuator (index into c.actuators)
  std::vector<char> first(na, 1);
  CycleDoneTally done_tally(c.instance, c.actuator, na);  // lockstep
  uint64_t frames = 0, adc_seq = 0;
  // iio: one frame from the files, stamped with the tick's time.
  const auto read_frame = [&](uint64_t tick, int64_t stamp) {
    const iio::AdcVolts v = adc_port->read();
    msg::AdcFrame f{};
    f.seq = adc_seq++;
    f.sample_time_ns = f.source_time_ns = stamp;
    f.actuator_id = c.actuator;
    f.tick = tick;
    f.laser_V = v.laser_V;
    f.current_monitor_V = v.current_monitor_V;
    f.voltage_monitor_V = v.voltage_monitor_V;
    return f;
  };
  PeriodicSchedule sched(c.period_ns);
  sched.start(monotonic_ns());
  LatencyStats sched_stats;
  uint64_t rt_tick = 0;
  bool waiting_for_command = false;
  // One processing step: in the readers' listeners, and in the main thread after each wake-up.
  const auto step = [&] {
    for (const auto& cmd : cmd_r.take()) {
      if (const auto i = index_of(c.actuators, cmd.actuator_id)) nodes[*i].on_command(cmd);
    }
    if (adc_r) {
      const auto fs = adc_r->take();
      for (const auto& f : fs) {
        const auto i = index_of(c.actuators, f.actuator_id);
        if (!i) continue;
        if (c.mode == Mode::kRealtime) pending[*i].clear();  // latest frame only
        pending[*i].push_back(f);
      }
      if (!fs.empty()) sh.input_seen();
    } else if (tick_r) {
      // The frame of tick k is in the files while the plant waits for our CycleDone k; it
      // is read when processed (below), after the command of tick k-1.
      const auto ticks = tick_r->take();
      for (const auto& t : ticks) {
        msg::AdcFrame f{};
        f.tick = t.tick;
        f.sample_time_ns = t.sample_time_ns;
        pending[0].push_back(f);
      }
      if (!ticks.empty()) sh.input_seen();
    } else {
      const int64_t now_m = monotonic_ns();
      if (now_m >= sched.next_deadline()) {
        sched.tick(now_m, &sched_stats);
        const msg::AdcFrame f = read_frame(rt_tick++, realtime_ns());
        adc_w->write(f);
        pending[0].push_back(f);
      }
    }
    waiting_for_command = false;
    for (size_t i = 0; i < na; ++i) {
      auto& node = nodes[i];
      while (!pending[i].empty()) {
        msg::AdcFrame& f = pending[i].front();
        if (c.mode == Mode::kLockstep && !first[i] &&
            !(node.last_command_time_ns() &&
              *node.last_command_time_ns() >= f.sample_time_ns - c.period_ns)) {
          waiting_for_command = true;
          break;  // the command of the previous tick is not in yet
        }
        if (tick_r) {
          f = read_frame(f.tick, f.sample_time_ns);
          adc_w->write(f);
        }
        const int64_t t0 = monotonic_ns();
        meas_w.write(node.step(f));
        ++frames;
        first[i] = 0;
        if (done_w) {
          // once every actuator's Measurement of this tick is out
          if (const auto d = done_tally.done(f.tick, f.sample_time_ns)) done_w->write(*d);
          stats.add(monotonic_ns() - t0);
        } else {
          stats.add(realtime_ns() - f.sample_time_ns, c.period_ns);
        }
        pending[i].pop_front();
      }
    }
  };
  const bool timer = device == DeviceBackend::kIio && c.mode == Mode::kRealtime;
  auto dispatch = sh.dispatch(step);
  for (;;) {
    int64_t next_deadline = 0;
    {
      auto lk = sh.lock();
      next_deadline = sched.next_deadline();
    }
    const auto timeout =
        timer ? std::chrono::nanoseconds(std::max<int64_t>(0, next_deadline - monotonic_ns()))
              : std::chrono::nanoseconds(std::chrono::milliseconds(50));
    if (!sh.wait(timeout)) break;
    sh.step();
    auto lk = sh.lock();
    if (c.mode == Mode::kLockstep)
      sh.check_inactivity(!waiting_for_command ? (tick_r ? "ClockTick" : "AdcFrame")
                                               : "VoltageCommand");
  }
  { auto stopped = std::move(dispatch); }  // listeners off before the summary reads the nodes
  uint64_t dropouts = 0, outliers = 0, saturations = 0, estimator_resets = 0;
  for (const auto& node : nodes) {
    dropouts += node.dropouts();
    outliers += node.outliers();
    saturations += node.saturations();
    estimator_resets += node.estimator_resets();
  }
  // One write: the services of a container share stderr.
  std::cerr << (c.instance + ": exit (" + sh.end_reason + ")\n");
  print_summary(c,
                {{"mode", to_string(c.mode)},
                 {"device", to_string(device)},
                 {"actuators", na},
                 {"frames", frames},
                 {"dropouts", dropouts},
                 {"outliers", outliers},
                 {"saturations", saturations},
                 {"estimator_resets", estimator_resets},
                 {c.mode == Mode::kLockstep ? "compute" : "adc_to_measurement", stats.summary()}});
  return sh.finish();
}

}  // namespace hasel::services
