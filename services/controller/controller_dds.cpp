// The controller service on DDS (see main.cpp for what it does and services/README.md for its
// configuration).
#include "controller_dds.hpp"

#include <deque>
#include <iostream>
#include <map>
#include <thread>
#include <vector>

#include "controller_node.hpp"
#include "hasel/control/config_files.hpp"
#include "hasel/service/calibration_config.hpp"
#include "hasel/service/cycle_done.hpp"
#include "hasel/service/log_line.hpp"
#include "hasel/service/runtime.hpp"

namespace hasel::services {

using namespace hasel::service;

namespace {
/// Further into the plant's run than this at start: a restart mid-run.
constexpr double kMidRun_s = 0.5;
}  // namespace

int run_controller(const Options& opt, Signals& sig) {
  const Common c = load_common(opt, "controller");
  c.section.allow_only({"controller_file", "status_every", "actuators", "actuator_count",
                        "resume_gap_periods", "resume_rate_mps", "resume_slew_V_per_s",
                        "resume_reanchor_m", "resume_outage_periods", "bumpless_start",
                        "reference_timeout_s"});
  const std::string ctl_path = c.section.has("controller_file") ? c.section.path("controller_file")
                                                                : c.root.path("controller_file");
  const auto cf = control::load_controller_file(ctl_path);
  services::ControllerServiceConfig cfg;
  cfg.model = service::controller_model(c.root);
  cfg.controller = cf.controller;
  cfg.controller.period_s = c.period_s;
  cfg.resume_gap_periods = c.section.number("resume_gap_periods", cfg.resume_gap_periods, 0, 1e6);
  cfg.resume_rate_mps = c.section.number("resume_rate_mps", cfg.resume_rate_mps, 1e-6, 10);
  cfg.resume_slew_V_per_s =
      c.section.number("resume_slew_V_per_s", cfg.resume_slew_V_per_s, 1.0, 1e9);
  cfg.resume_reanchor_m = c.section.number("resume_reanchor_m", cfg.resume_reanchor_m, 1e-9, 1.0);
  cfg.resume_outage_periods =
      c.section.number("resume_outage_periods", cfg.resume_outage_periods, 0, 1e6);
  cfg.bumpless_start = c.section.boolean("bumpless_start", cfg.bumpless_start);
  cfg.reference_timeout_s =
      c.section.number("reference_timeout_s", cfg.reference_timeout_s, 0, 1e6);
  const auto status_every = c.section.integer("status_every", 1, 1, 1000000);
  const size_t na = c.actuators.size();
  std::deque<services::ControllerServiceNode> nodes;  // deque: nodes are not moved
  for (uint32_t a : c.actuators) {
    cfg.actuator_id = a;
    nodes.emplace_back(cfg);
  }

  Shell sh(c, sig);
  auto& pp = sh.participant();
  dds::Topic<msg::Reference> ref_t(pp);
  dds::DataReader<msg::Reference> ref_r(pp, ref_t, stream_qos<msg::Reference>(c.mode, c.partition));
  dds::Topic<msg::Measurement> meas_t(pp);
  dds::DataReader<msg::Measurement> meas_r(pp, meas_t,
                                           stream_qos<msg::Measurement>(c.mode, c.partition));
  dds::Topic<msg::VoltageCommand> cmd_t(pp);
  dds::DataWriter<msg::VoltageCommand> cmd_w(pp, cmd_t,
                                             stream_qos<msg::VoltageCommand>(c.mode, c.partition)
                                                 .user_data(std::string(kControllerWriterRole)));
  dds::Topic<msg::ControllerStatus> st_t(pp);
  dds::DataWriter<msg::ControllerStatus> st_w(pp, st_t);
  dds::Topic<msg::CycleDone> done_t(pp);
  std::unique_ptr<dds::DataWriter<msg::CycleDone>> done_w;
  sh.listen(ref_r);
  sh.listen(meas_r);
  require_matched(meas_r, "Measurement input", c.startup_timeout_s, sig);
  require_matched(ref_r, "Reference input", c.startup_timeout_s, sig);
  require_matched(cmd_w, "VoltageCommand output", c.startup_timeout_s, sig);
  if (c.mode == Mode::kLockstep) {
    done_w = std::make_unique<dds::DataWriter<msg::CycleDone>>(
        pp, done_t, stream_qos<msg::CycleDone>(c.mode, c.partition));
    require_matched(*done_w, "CycleDone output", c.startup_timeout_s, sig);
  }
  // Real time: started mid-run (a restart) if the plant has been RUNNING for a while, by the
  // run start its heartbeat carries. At a normal start the plant waits for this process, so it
  // is not RUNNING yet: a short look only.
  if (c.mode == Mode::kRealtime) {
    const std::string plant =
        instance_name("plant_simulator", actuators_of(c.root, "plant_simulator", c.cli_actuator));
    const int64_t look_end = monotonic_ns() + 300'000'000;
    sh.peers().poll();
    while (!sh.peers().running(plant) && monotonic_ns() < look_end && !sig.stop_requested()) {
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
      sh.peers().poll();
    }
    const int64_t run_start = sh.peers().run_start_ns(plant);
    const double into_run_s = static_cast<double>(realtime_ns() - run_start) * 1e-9;
    if (sh.peers().running(plant) && run_start > 0 && into_run_s > kMidRun_s) {
      service::LogLine() << c.instance << ": started " << into_run_s << " s into " << plant
                         << "'s run: a reference away from the measured stroke is re-approached";
      for (auto& node : nodes) node.set_started_mid_run(true);
    }
  }
  sh.set_running();
  LatencyStats stats;
  // Per actuator (index into c.actuators).
  std::vector<std::deque<msg::Measurement>> pending(na);
  std::vector<std::map<int64_t, msg::Reference>> refs(na);  // lockstep: by sample time
  CycleDoneTally done_tally(c.instance, c.actuator, na);    // lockstep
  std::vector<uint64_t> steps_of(na, 0), status_seq(na, 0);
  std::vector<char> ref_lost(na, 0);  // per actuator: in HOLD for a lost reference
  uint64_t steps = 0;
  bool waiting_for_reference = false;
  // One processing step: in the readers' listeners, and in the main thread after each wake-up.
  const auto step = [&] {
    for (const auto& r : ref_r.take()) {
      const auto i = index_of(c.actuators, r.actuator_id);
      if (!i) continue;
      if (c.mode == Mode::kLockstep)
        refs[*i][r.sample_time_ns] = r;
      else
        nodes[*i].on_reference(r);
    }
    const auto ms = meas_r.take();
    for (const auto& m : ms) {
      const auto i = index_of(c.actuators, m.actuator_id);
      if (!i) continue;
      if (c.mode == Mode::kRealtime) pending[*i].clear();  // latest sample only
      pending[*i].push_back(m);
    }
    if (!ms.empty()) sh.input_seen();
    waiting_for_reference = false;
    for (size_t i = 0; i < na; ++i) {
      auto& node = nodes[i];
      while (!pending[i].empty()) {
        const msg::Measurement& m = pending[i].front();
        if (c.mode == Mode::kLockstep) {
          auto it = refs[i].find(m.sample_time_ns);
          if (it == refs[i].end()) {  // its reference is not in yet
            waiting_for_reference = true;
            break;
          }
          node.on_reference(it->second);
          refs[i].erase(refs[i].begin(), std::next(it));
        }
        const int64_t t0 = monotonic_ns();
        auto out = node.step(m, c.mode == Mode::kRealtime ? t0 : 0);
        cmd_w.write(out.command);
        if (node.reference_lost() != static_cast<bool>(ref_lost[i])) {
          ref_lost[i] = node.reference_lost();
          const std::string who = instance_name(c.kind, c.actuators[i]);
          if (ref_lost[i]) {
            service::LogLine() << who
                               << ": reference lost (none for more than reference_timeout_s = "
                               << cfg.reference_timeout_s << " s): holding position at "
                               << node.reference()->q_ref_m * 1e3 << " mm (HOLD)";
          } else {
            service::LogLine() << who << ": reference back at " << node.reference()->q_ref_m * 1e3
                               << " mm: re-approaching it from " << m.q_est_m * 1e3 << " mm";
          }
        }
        if (c.mode == Mode::kLockstep) {
          stats.add(monotonic_ns() - t0);
        } else {
          stats.add(realtime_ns() - m.source_time_ns, c.period_ns);
        }
        out.status.deadline_misses = stats.deadline_misses();
        const uint64_t k = steps_of[i]++;  // per actuator: every actuator gets its status
        if (k % static_cast<uint64_t>(status_every) == 0 || c.mode == Mode::kRealtime) {
          if (k % 50 == 0 || c.mode == Mode::kLockstep) {
            out.status.latency_p50_ns = stats.p50();
            out.status.latency_p99_ns = stats.p99();
            out.status.latency_max_ns = stats.max();
            out.status.seq =
                status_seq[i]++;  // published samples: the recorder counts gaps as loss
            st_w.write(out.status);
          }
        }
        ++steps;
        const uint64_t tick = tick_of(m.sample_time_ns, c.period_ns);
        if (done_w) {  // once every actuator's command of this tick is out
          if (const auto d = done_tally.done(tick, m.sample_time_ns)) done_w->write(*d);
        }
        pending[i].pop_front();
      }
    }
  };
  auto dispatch = sh.dispatch(step);
  while (sh.wait(std::chrono::milliseconds(50))) {
    sh.step();
    auto lk = sh.lock();
    if (c.mode == Mode::kLockstep)
      sh.check_inactivity(waiting_for_reference ? "Reference" : "Measurement");
  }
  { auto stopped = std::move(dispatch); }  // listeners off before the summary reads the nodes
  // One write: the services of a container share stderr.
  std::cerr << (c.instance + ": exit (" + sh.end_reason + ")\n");
  uint64_t resumes = 0, outages = 0, reference_losses = 0, bumpless = 0;
  for (const auto& n : nodes) {
    resumes += n.resumes();
    outages += n.outages();
    reference_losses += n.reference_losses();
    bumpless += n.bumpless_started() ? 1 : 0;
  }
  print_summary(c, {{"mode", to_string(c.mode)},
                    {"actuators", na},
                    {"steps", steps},
                    {"resumes", resumes},
                    {"amplifier_outages", outages},
                    {"reference_losses", reference_losses},
                    {"bumpless_starts", bumpless},
                    {c.mode == Mode::kLockstep ? "compute" : "adc_to_command", stats.summary()}});
  return sh.finish();
}

}  // namespace hasel::services
