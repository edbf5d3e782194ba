// sensor_acquisition service: hasel/dev/adc_frame -> hasel/eng/measurement (calibration,
// dropout/outlier/saturation flags, state estimator). Also reads hasel/eng/voltage_command
// (the estimator's prediction input). lockstep: frame k is processed once the command of tick
// k-1 is in (CycleDone per frame).
#include <deque>
#include <iostream>

#include "calibration_config.hpp"
#include "hasel/control/config_files.hpp"
#include "hasel/model/model_file.hpp"
#include "hasel/service/runtime.hpp"
#include "sensor_acquisition_node.hpp"

using namespace hasel;
using namespace hasel::service;

int main(int argc, char** argv) {
  Signals& sig = Signals::install();
  const auto opt = parse_args(argc, argv, "sensor_acquisition",
                              "AdcFrame -> Measurement: calibration, fault flags, state estimator.");
  if (!opt) return 0;
  return run_main("sensor_acquisition", [&] {
    const Common c = load_common(*opt, "sensor_acquisition");
    c.section.allow_only({"detection", "controller_file"});
    services::SensorAcquisitionConfig cfg;
    cfg.actuator_id = c.actuator;
    cfg.calibration = services::parse_calibration(c.root.section("calibration"));
    const Config d = c.section.section("detection");
    d.allow_only({"laser_min_V", "laser_max_V", "adc_rail_V", "outlier_jump_m", "outlier_accept_after"});
    cfg.detection.laser_min_V = d.number("laser_min_V", cfg.detection.laser_min_V, -10, 10);
    cfg.detection.laser_max_V = d.number("laser_max_V", cfg.detection.laser_max_V, -10, 10);
    cfg.detection.adc_rail_V = d.number("adc_rail_V", cfg.detection.adc_rail_V, 0.1, 100);
    cfg.detection.outlier_jump_m = d.number("outlier_jump_m", cfg.detection.outlier_jump_m, 1e-9, 1);
    cfg.detection.outlier_accept_after =
        static_cast<int>(d.integer("outlier_accept_after", cfg.detection.outlier_accept_after, 0, 100000));
    const std::string ctl_path =
        c.section.has("controller_file") ? c.section.path("controller_file") : c.root.path("controller_file");
    const auto cf = control::load_controller_file(ctl_path);
    cfg.estimator = cf.estimator;
    cfg.nominal_mass_kg = cf.controller.nominal_mass_kg;
    cfg.model = services::controller_model(c.root);
    if (c.root.has("scenario")) cfg.start_m = control::load_scenario_file(c.root.path("scenario")).config.start_m;
    services::SensorAcquisitionNode node(cfg);

    Shell sh(c, sig);
    auto& pp = sh.participant();
    dds::Topic<msg::AdcFrame> adc_t(pp);
    dds::DataReader<msg::AdcFrame> adc_r(pp, adc_t, stream_qos<msg::AdcFrame>(c.mode, c.partition));
    dds::Topic<msg::VoltageCommand> cmd_t(pp);
    dds::DataReader<msg::VoltageCommand> cmd_r(pp, cmd_t, stream_qos<msg::VoltageCommand>(c.mode, c.partition));
    dds::Topic<msg::Measurement> meas_t(pp);
    dds::DataWriter<msg::Measurement> meas_w(pp, meas_t, stream_qos<msg::Measurement>(c.mode, c.partition));
    dds::Topic<msg::CycleDone> done_t(pp);
    std::unique_ptr<dds::DataWriter<msg::CycleDone>> done_w;
    sh.attach(adc_r);
    sh.attach(cmd_r);
    require_matched(adc_r, "AdcFrame input", c.startup_timeout_s, sig);
    require_matched(meas_w, "Measurement output", c.startup_timeout_s, sig);
    if (c.mode == Mode::kLockstep) {
      done_w = std::make_unique<dds::DataWriter<msg::CycleDone>>(
          pp, done_t, stream_qos<msg::CycleDone>(c.mode, c.partition));
      require_matched(cmd_r, "VoltageCommand input", c.startup_timeout_s, sig);
      require_matched(*done_w, "CycleDone output", c.startup_timeout_s, sig);
    }
    sh.set_running();
    LatencyStats stats;
    std::deque<msg::AdcFrame> pending;
    uint64_t done_seq = 0, frames = 0;
    bool first = true;
    while (sh.wait(std::chrono::milliseconds(50))) {
      for (const auto& cmd : cmd_r.take()) {
        if (cmd.actuator_id == c.actuator) node.on_command(cmd);
      }
      auto fs = adc_r.take();
      if (c.mode == Mode::kRealtime && fs.size() > 1) fs.erase(fs.begin(), fs.end() - 1);
      for (const auto& f : fs) {
        if (f.actuator_id == c.actuator) pending.push_back(f);
      }
      if (!fs.empty()) sh.input_seen();
      while (!pending.empty()) {
        const msg::AdcFrame& f = pending.front();
        if (c.mode == Mode::kLockstep && !first &&
            !(node.last_command_time_ns() && *node.last_command_time_ns() >= f.sample_time_ns - c.period_ns)) {
          break;  // the command of the previous tick is not in yet
        }
        const int64_t t0 = monotonic_ns();
        meas_w.write(node.step(f));
        ++frames;
        first = false;
        if (done_w) {
          msg::CycleDone d{};
          d.seq = done_seq++;
          d.sample_time_ns = d.source_time_ns = f.sample_time_ns;
          dds::set_string(d.service, c.instance);
          d.actuator_id = c.actuator;
          d.tick = f.tick;
          done_w->write(d);
          stats.add(monotonic_ns() - t0);
        } else {
          stats.add(realtime_ns() - f.sample_time_ns, c.period_ns);
        }
        pending.pop_front();
      }
      if (c.mode == Mode::kLockstep) sh.check_inactivity(pending.empty() ? "AdcFrame" : "VoltageCommand");
    }
    std::cerr << c.instance << ": exit (" << sh.end_reason << ")\n";
    print_summary(c.instance, {{"mode", to_string(c.mode)}, {"frames", frames},
                               {"dropouts", node.dropouts()}, {"outliers", node.outliers()},
                               {"saturations", node.saturations()},
                               {c.mode == Mode::kLockstep ? "compute" : "adc_to_measurement", stats.summary()}});
    return 0;
  });
}
