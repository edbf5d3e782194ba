#include "run_health.hpp"

#include <cmath>
#include <exception>
#include <map>
#include <set>

#include "hasel/dds/topics.hpp"
#include "hasel/recording/export.hpp"
#include "hasel/recording/reader.hpp"
#include "plot_figures.hpp"

namespace hasel::cli {

namespace tn = hasel::dds::topic_names;

std::vector<std::string> topics_written_by(const std::string& program) {
  static const std::map<std::string, std::vector<std::string_view>> kWrites = {
      {"reference_generator", {tn::kReference}},
      {"sensor_acquisition", {tn::kMeasurement}},
      {"controller", {tn::kVoltageCommand, tn::kControllerStatus}},
      {"amplifier_output", {tn::kDacCommand, tn::kAmplifierStatus}},
      {"plant_simulator", {tn::kAdcFrame, tn::kSimTruth}},
  };
  const auto it = kWrites.find(program);
  if (it == kWrites.end()) return {};
  std::vector<std::string> out(it->second.begin(), it->second.end());
  out.emplace_back(tn::kHeartbeat);  // every service
  return out;
}

std::vector<deploy::TopicLoss> topic_losses(const std::vector<recording::StreamStats>& streams,
                                            const std::set<std::string>& head_counts) {
  std::map<std::string, deploy::TopicLoss> by;
  for (const auto& s : streams) {
    auto& l = by[s.topic];
    l.topic = s.topic;
    l.lost += s.lost + (head_counts.count(s.topic) ? s.head() : 0);
    l.received += s.received;
  }
  std::vector<deploy::TopicLoss> out;
  for (auto& [k, l] : by) out.push_back(l);
  return out;
}

io::Experiment rows_with_command(const io::Experiment& e) {
  const std::vector<double>* v = e.has("v_cmd_V") ? &e.column("v_cmd_V") : nullptr;
  const std::vector<double>* qr = e.has("q_ref_m") ? &e.column("q_ref_m") : nullptr;
  // Only the head goes: from the first row with both on, every row is judged (a non-finite
  // command or reference later in the run is kept, and fails the check).
  std::size_t first = 0;
  while (first < e.rows() &&
         ((v && !std::isfinite((*v)[first])) || (qr && !std::isfinite((*qr)[first]))))
    ++first;
  io::Experiment out = e;
  for (auto& c : out.values) c.erase(c.begin(), c.begin() + static_cast<std::ptrdiff_t>(first));
  return out;
}

std::set<std::string> streamed_topics(const std::vector<recording::TopicSchema>& topics) {
  std::set<std::string> out;
  for (const auto& t : topics) {
    if (t.profile == "control_stream" || t.profile == "lockstep") out.insert(t.topic);
  }
  return out;
}

void judge_recording(deploy::Verdict& v, const RecordingScope& sc,
                     const deploy::HealthThresholds& t, const std::string& who) {
  try {
    const recording::RecordingReader rd(sc.db);
    v.add_recorder_losses(topic_losses(rd.losses(), streamed_topics(rd.topics())),
                          sc.expected_topics, t);
    // Tracking: where the run has a reference (its scenario's metrics settings with it).
    if (!sc.reference) return;
    const auto ids = rd.actuators(std::string(tn::kMeasurement));
    std::vector<std::optional<uint32_t>> which;
    if (ids.size() > 1) {
      for (uint32_t id : ids) which.emplace_back(id);
    } else {
      which.emplace_back();
    }
    for (const auto& id : which) {
      const std::string what = id ? "actuator " + std::to_string(*id) + " tracking RMS error"
                                  : std::string("tracking RMS error");
      recording::ExportOptions eo;
      eo.actuator = id;
      eo.partition = sc.partition;
      const recording::ExportResult r = recording::export_experiment(sc.db, eo);
      if (!r.experiment.has("q_ref_m")) {
        v.add_missing(what + " (the run has a reference" +
                      (sc.scenario.empty() ? std::string() : ", the scenario " + sc.scenario) +
                      "; the recording has no Reference row)");
        continue;
      }
      const io::Experiment judged = rows_with_command(r.experiment);
      if (judged.rows() == 0) {
        v.add_missing(what + " (no row of the recording has both a command and a reference)");
        continue;
      }
      const CsvMetrics m = csv_metrics(judged, sc.scenario);
      v.add_tracking_rms(m.metrics.finite ? m.metrics.rms_error_m : NAN, t, what);
    }
  } catch (const std::exception& e) {
    v.add_missing(who + "'s recording " + sc.db + " (" + e.what() + ")");
  }
}

}  // namespace hasel::cli
