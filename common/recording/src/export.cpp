#include "hasel/recording/export.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <string>
#include <vector>

#include "hasel/dds/topics.hpp"
#include "hasel/recording/reader.hpp"
#include "hasel/recording/segments.hpp"

namespace hasel::recording {
namespace {

namespace tn = hasel::dds::topic_names;
constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

// For each t in `at` (ascending), the value of the latest source sample with time <= t; NaN
// before the first one.
std::vector<double> nearest_previous(const std::vector<double>& at,
                                     const std::vector<double>& src_t,
                                     const std::vector<double>& src_v) {
  std::vector<double> out(at.size(), kNaN);
  size_t j = 0;
  double last = kNaN;
  for (size_t i = 0; i < at.size(); ++i) {
    while (j < src_t.size() && src_t[j] <= at[i]) last = src_v[j++];
    out[i] = last;
  }
  return out;
}

// First value of `key` anywhere in the JSON documents (depth first).
const nlohmann::json* find_key(const nlohmann::json& j, const std::string& key) {
  if (j.is_object()) {
    auto it = j.find(key);
    if (it != j.end()) return &*it;
    for (const auto& [k, v] : j.items()) {
      if (const auto* r = find_key(v, key)) return r;
    }
  } else if (j.is_array()) {
    for (const auto& v : j) {
      if (const auto* r = find_key(v, key)) return r;
    }
  }
  return nullptr;
}

std::vector<nlohmann::json> parsed_configs(const RecordingReader& r) {
  std::vector<nlohmann::json> out;
  for (const RunConfigRow& c : r.run_configs()) {
    try {
      out.push_back(nlohmann::json::parse(c.config_json));
    } catch (const std::exception&) {
      // not JSON: nothing to look up in it
    }
  }
  return out;
}

std::optional<double> config_number(const std::vector<nlohmann::json>& cfgs,
                                    std::initializer_list<const char*> keys) {
  for (const char* k : keys) {
    for (const auto& c : cfgs) {
      if (const auto* v = find_key(c, k); v && v->is_number()) return v->get<double>();
    }
  }
  return std::nullopt;
}

}  // namespace

namespace {

ExportResult export_segment(const std::string& path, const ExportOptions& opt) {
  RecordingReader r(path);
  const std::string meas(tn::kMeasurement);
  if (r.count(meas) == 0) {
    throw RecordingError(path + ": no Measurement samples (topic " + meas + ") to export");
  }
  const auto acts = r.actuators(meas);
  ExportResult res;
  auto list = [&] {
    std::string s;
    for (uint32_t a : acts) s += (s.empty() ? "" : ", ") + std::to_string(a);
    return s;
  };
  if (opt.actuator) {
    if (std::find(acts.begin(), acts.end(), *opt.actuator) == acts.end()) {
      throw RecordingError(path + ": no Measurement of actuator " + std::to_string(*opt.actuator) +
                           " (recorded: " + list() + ")");
    }
    res.actuator = *opt.actuator;
  } else if (acts.size() > 1) {
    throw RecordingError(path + ": Measurement of several actuators (" + list() +
                         "): choose one with --actuator");
  } else {
    res.actuator = acts.front();
  }
  const uint32_t a = res.actuator;
  const auto m = r.columns(meas, {"sample_time_ns", "q_m", "i_A", "q_est_m"}, a);
  const std::vector<double>& t = m[0];

  // The rig's partition of the device/simulation topics (the shadow's is another).
  std::optional<std::string> part = opt.partition;
  if (!part) {
    std::set<std::string> seen;
    for (std::string_view tp : {tn::kSimTruth, tn::kDacCommand, tn::kAdcFrame}) {
      for (const auto& p : r.partitions(std::string(tp))) {
        if (!opt.shadow || p != *opt.shadow) seen.insert(p);
      }
    }
    if (seen.size() > 1) {
      std::string l;
      for (const auto& p : seen) l += (l.empty() ? "" : ", ") + p;
      throw RecordingError(path + ": device topics recorded in several partitions (" + l +
                           "): choose the rig's with --partition (and the twin's with --shadow)");
    }
    if (!seen.empty()) part = *seen.begin();
  }
  if (opt.partition) {
    // A partition that matches nothing would silently drop v_V, q_true_m, ... to other sources.
    std::set<std::string> recorded;
    for (std::string_view tp : {tn::kSimTruth, tn::kDacCommand, tn::kAdcFrame}) {
      for (const auto& p : r.partitions(std::string(tp))) {
        if (r.count(std::string(tp), {}, p) > 0) recorded.insert(p);
      }
    }
    if (!recorded.empty() && !recorded.count(*opt.partition)) {
      std::string l;
      for (const auto& p : recorded) l += (l.empty() ? "'" : ", '") + p + "'";
      throw RecordingError(path + ": --partition '" + *opt.partition +
                           "' matches no recorded partition of the device/simulation topics "
                           "(recorded: " +
                           l + ")");
    }
  }
  res.partition = part.value_or("");
  const auto partitioned = [](std::string_view topic) {
    return topic.rfind("hasel/dev/", 0) == 0 || topic.rfind("hasel/sim/", 0) == 0;
  };
  auto stream_in = [&](std::string_view topic, const std::string& field,
                       const std::optional<std::string>& p) -> std::optional<std::vector<double>> {
    const std::string name(topic);
    if (r.count(name, a, p) == 0) return std::nullopt;
    const auto c = r.columns(name, {"sample_time_ns", field}, a, p);
    return nearest_previous(t, c[0], c[1]);
  };
  auto stream = [&](std::string_view topic, const std::string& field) {
    return stream_in(topic, field, partitioned(topic) ? part : std::nullopt);
  };

  const auto cfgs = parsed_configs(r);
  std::vector<double> v;
  std::vector<std::pair<std::string, std::vector<double>>> extra;
  const bool truth = r.count(std::string(tn::kSimTruth), a, part) > 0;
  const std::vector<double> v_monitor = r.columns(meas, {"v_monitor_V"}, a)[0];
  extra.emplace_back("v_monitor_V", v_monitor);
  std::optional<double> load_mass;
  if (truth) {
    v = *stream(tn::kSimTruth, "v_applied_V");
    res.v_source = "SimTruth.v_applied_V";
    extra.emplace_back("q_true_m", *stream(tn::kSimTruth, "q_m"));
    extra.emplace_back("p_kgmps", *stream(tn::kSimTruth, "p_kgmps"));
    extra.emplace_back("Q_C", *stream(tn::kSimTruth, "Q_C"));
    extra.emplace_back("H_J", *stream(tn::kSimTruth, "H_J"));
    extra.emplace_back("i_true_A", *stream(tn::kSimTruth, "i_A"));
    const auto lm = *stream(tn::kSimTruth, "load_mass_kg");
    extra.emplace_back("load_mass_kg", lm);
    for (double x : lm) {
      if (!std::isnan(x)) {
        load_mass = x;
        break;
      }
    }
  } else {
    // Hardware: the amplifier's measured output (its monitor) is what drove the actuator; the
    // DAC command times the gain is only the ideal (kept as v_dac_V when both exist).
    const bool dac = r.count(std::string(tn::kDacCommand), a, part) > 0;
    std::optional<double> gain = opt.dac_gain;
    if (!gain)
      gain = config_number(cfgs, {"dac_gain", "amplifier_gain", "gain_V_per_V", "hv_gain"});
    std::optional<std::vector<double>> v_dac;
    if (dac && gain) {
      v_dac = *stream(tn::kDacCommand, "dac_V");
      for (double& x : *v_dac) x *= *gain;
    }
    bool monitor = false;
    for (double x : v_monitor) monitor = monitor || std::isfinite(x);
    if (monitor) {
      v = v_monitor;
      res.v_source = "Measurement.v_monitor_V";
      if (v_dac) extra.emplace_back("v_dac_V", *v_dac);
    } else if (v_dac) {
      v = *v_dac;
      res.v_source = "DacCommand.dac_V x " + std::to_string(*gain);
    } else if (r.count(std::string(tn::kAmplifierStatus), a) > 0) {
      v = *stream(tn::kAmplifierStatus, "output_V");
      res.v_source = "AmplifierStatus.output_V";
    } else if (dac) {
      throw RecordingError(path + ": actuator " + std::to_string(a) +
                           ": voltage only as DacCommand and no amplifier gain in the run "
                           "configs: give it (hasel export --dac-gain)");
    } else {
      v = v_monitor;
      res.v_source = "Measurement.v_monitor_V";
    }
  }
  if (auto q_ref = stream(tn::kReference, "q_ref_m")) extra.emplace_back("q_ref_m", *q_ref);
  if (auto v_cmd = stream(tn::kVoltageCommand, "v_cmd_V")) extra.emplace_back("v_cmd_V", *v_cmd);
  extra.emplace_back("q_est_m", m[3]);
  if (opt.shadow) {
    // The shadow twin: the model's answer to the rig's own DAC commands.
    if (r.count(std::string(tn::kSimTruth), a, opt.shadow) == 0) {
      throw RecordingError(path + ": no SimTruth of actuator " + std::to_string(a) +
                           " in partition '" + *opt.shadow +
                           "' (the shadow twin's); recorded partitions of " +
                           std::string(tn::kSimTruth) + ": " + [&] {
                             std::string l;
                             for (const auto& p : r.partitions(std::string(tn::kSimTruth)))
                               l += (l.empty() ? "" : ", ") + ("'" + p + "'");
                             return l.empty() ? std::string("none") : l;
                           }());
    }
    extra.emplace_back("q_sim_m", *stream_in(tn::kSimTruth, "q_m", opt.shadow));
    extra.emplace_back("i_sim_A", *stream_in(tn::kSimTruth, "i_A", opt.shadow));
    extra.emplace_back("v_sim_V", *stream_in(tn::kSimTruth, "v_applied_V", opt.shadow));
    extra.emplace_back("Q_sim_C", *stream_in(tn::kSimTruth, "Q_C", opt.shadow));
  }

  size_t first = 0;
  while (first < v.size() && std::isnan(v[first])) ++first;
  if (first == v.size()) {
    throw RecordingError(path + ": actuator " + std::to_string(a) + ": no " + res.v_source +
                         " sample at or before any Measurement");
  }
  res.dropped_leading = first;
  auto tail = [first](const std::vector<double>& x) {
    return std::vector<double>(x.begin() + static_cast<std::ptrdiff_t>(first), x.end());
  };
  std::vector<double> ts = tail(t);
  const double t0 = ts.front();
  for (double& x : ts) x = (x - t0) * 1e-9;

  io::Experiment& e = res.experiment;
  e.source = path;
  e.columns = {"t_s", "v_V", "q_m", "i_A"};
  e.values = {ts, tail(v), tail(m[1]), tail(m[2])};
  for (auto& [name, col] : extra) {
    e.columns.push_back(name);
    e.values.push_back(tail(col));
  }
  if (!load_mass) load_mass = config_number(cfgs, {"load_mass_kg"});
  if (load_mass) e.meta["load_mass_kg"] = *load_mass;
  for (const auto& c : cfgs) {
    if (const auto* mf = find_key(c, "model_file"); mf && mf->is_string()) {
      e.meta["model_file"] = *mf;
      break;
    }
  }
  e.meta["description"] = "exported from recording " + path + ", actuator " + std::to_string(a) +
                          ", v_V from " + res.v_source;
  e.meta["recording"] = path;
  e.meta["actuator_id"] = a;
  e.meta["v_source"] = res.v_source;
  e.meta["partition"] = res.partition;
  if (opt.shadow) e.meta["shadow_partition"] = *opt.shadow;
  e.meta["t0_sample_time_ns"] = static_cast<int64_t>(t0);
  std::set<std::string> runs;
  for (const RunConfigRow& c : r.run_configs()) {
    if (!c.run_id.empty()) runs.insert(c.run_id);
  }
  if (!runs.empty()) e.meta["run_ids"] = runs;
  uint64_t lost = 0;
  for (const StreamStats& s : r.losses()) {
    if (s.key == "actuator_id=" + std::to_string(a)) lost += s.lost;  // this actuator's streams
  }
  e.meta["recorded_lost_samples"] = lost;
  const auto meta = r.meta();
  const auto clean = meta.find("clean_shutdown");
  const bool closed_cleanly = clean != meta.end() && clean->second == "1";
  e.meta["clean_shutdown"] = closed_cleanly;
  if (!closed_cleanly && !t.empty()) {
    // The recorder died (kill -9, crash, power): what is there are its committed batches.
    char w[512];
    std::snprintf(w, sizeof w,
                  "%s: not closed cleanly (no clean_shutdown: the recorder was killed or crashed); "
                  "recovered its committed batches: actuator %u Measurement sample_time_ns "
                  "%lld..%lld (%.3f s, %zu rows); samples after them were not recorded",
                  path.c_str(), a, static_cast<long long>(t.front()),
                  static_cast<long long>(t.back()), (t.back() - t.front()) * 1e-9, t.size());
    res.warnings.push_back(w);
  }
  return res;
}

// The rows the recording misses between two segments of a run: per stream (topic and
// instance; the writers' handles are the recorder's own, new in each segment), the seq
// numbers between the last one of `a` and the first one of `b`.
struct StreamGap {
  uint64_t measurement = 0, all = 0;
  uint64_t meas_first = 0, meas_last = 0;  // the missing seq range of the Measurement
};
StreamGap stream_gap(const RecordingReader& a, const RecordingReader& b, uint32_t act) {
  std::map<std::pair<std::string, std::string>, uint64_t> last, first;
  for (const auto& s : a.losses()) {
    auto& l = last[{s.topic, s.key}];
    l = std::max(l, s.last_seq);
  }
  for (const auto& s : b.losses()) {
    const auto k = std::make_pair(s.topic, s.key);
    auto it = first.find(k);
    if (it == first.end() || s.first_seq < it->second) first[k] = s.first_seq;
  }
  StreamGap g;
  const std::string meas(tn::kMeasurement), key = "actuator_id=" + std::to_string(act);
  for (const auto& [k, f] : first) {
    const auto l = last.find(k);
    if (l == last.end() || f <= l->second + 1) continue;
    const uint64_t n = f - l->second - 1;
    g.all += n;
    if (k.first == meas && k.second == key) {
      g.measurement = n;
      g.meas_first = l->second + 1;
      g.meas_last = f - 1;
    }
  }
  return g;
}

}  // namespace

ExportResult export_experiment(const std::string& path, const ExportOptions& opt) {
  const std::vector<std::string> segs = segments_of(path);
  ExportResult res = export_segment(path, opt);
  if (segs.size() == 1) return res;
  ExportOptions o = opt;
  o.actuator = res.actuator;
  if (!o.partition && !res.partition.empty()) o.partition = res.partition;
  io::Experiment& e = res.experiment;
  const int64_t t0 = e.meta["t0_sample_time_ns"].get<int64_t>();
  nlohmann::json gaps = nlohmann::json::array();
  uint64_t lost = e.meta["recorded_lost_samples"].get<uint64_t>();
  for (size_t k = 1; k < segs.size(); ++k) {
    ExportResult next = export_segment(segs[k], o);
    const io::Experiment& n = next.experiment;
    // The gap: the last Measurement sample time of the segment before, the first of this one.
    const RecordingReader ra(segs[k - 1]), rb(segs[k]);
    const std::string meas(tn::kMeasurement);
    const auto ta = ra.columns(meas, {"sample_time_ns"}, res.actuator)[0];
    const auto tb = rb.columns(meas, {"sample_time_ns"}, res.actuator)[0];
    const auto g = stream_gap(ra, rb, res.actuator);
    const int64_t end_a = static_cast<int64_t>(ta.back()),
                  start_b = static_cast<int64_t>(tb.front());
    char w[640];
    std::snprintf(w, sizeof w,
                  "%s continues %s after a gap: actuator %u Measurement sample_time_ns %lld..%lld "
                  "(%.3f s) not recorded, %llu Measurement rows missing (seq %llu..%llu), %llu "
                  "rows of all topics",
                  segs[k].c_str(), segs[k - 1].c_str(), res.actuator, static_cast<long long>(end_a),
                  static_cast<long long>(start_b), (start_b - end_a) * 1e-9,
                  static_cast<unsigned long long>(g.measurement),
                  static_cast<unsigned long long>(g.meas_first),
                  static_cast<unsigned long long>(g.meas_last),
                  static_cast<unsigned long long>(g.all));
    res.warnings.push_back(w);
    for (auto& x : next.warnings) res.warnings.push_back(x);
    gaps.push_back({{"after", segs[k - 1]},
                    {"before", segs[k]},
                    {"last_sample_time_ns", end_a},
                    {"first_sample_time_ns", start_b},
                    {"measurement_rows_missing", g.measurement},
                    {"rows_missing", g.all}});
    lost += g.measurement + n.meta["recorded_lost_samples"].get<uint64_t>();
    // Rows of this segment after those before, on the first segment's clock; a column only
    // one of them has is NaN in the other's rows.
    const double shift = (n.meta["t0_sample_time_ns"].get<int64_t>() - t0) * 1e-9;
    const size_t rows_before = e.rows(), rows_new = n.rows();
    for (size_t c = 0; c < n.columns.size(); ++c) {
      if (!e.has(n.columns[c])) {
        e.columns.push_back(n.columns[c]);
        e.values.emplace_back(rows_before, kNaN);
      }
    }
    for (size_t c = 0; c < e.columns.size(); ++c) {
      auto& col = e.values[c];
      if (!n.has(e.columns[c])) {
        col.insert(col.end(), rows_new, kNaN);
        continue;
      }
      const auto& src = n.column(e.columns[c]);
      if (e.columns[c] == "t_s") {
        for (double x : src) col.push_back(x + shift);
      } else {
        col.insert(col.end(), src.begin(), src.end());
      }
    }
  }
  if (segs.back() != path) {
    // The run's end is the last segment's: clean if that one was closed cleanly.
    const auto meta = RecordingReader(segs.back()).meta();
    const auto c = meta.find("clean_shutdown");
    e.meta["clean_shutdown"] = c != meta.end() && c->second == "1";
  }
  e.meta["segments"] = segs;
  e.meta["segment_gaps"] = gaps;
  e.meta["recorded_lost_samples"] = lost;
  return res;
}

}  // namespace hasel::recording
