#include "hasel/observe/sample_json.hpp"

#include <algorithm>
#include <cctype>
#include <stdexcept>

#include "hasel/dds/topics.hpp"
#include "hasel/observe/observation.hpp"
#include "hasel/recording/rig_topics.hpp"

namespace hasel::observe {

using nlohmann::json;

namespace {

std::string lower(std::string_view s) {
  std::string out(s);
  std::transform(out.begin(), out.end(), out.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return out;
}

json value_json(const recording::FieldDef& f, const recording::Value& v) {
  if (std::holds_alternative<std::monostate>(v)) return nullptr;
  if (const auto* d = std::get_if<double>(&v)) return *d;
  if (const auto* s = std::get_if<std::string>(&v)) return *s;
  const int64_t i = std::get<int64_t>(v);
  switch (f.type) {
    case recording::FieldType::kBool:
      return i != 0;
    case recording::FieldType::kEnum:
      if (i >= 0 && static_cast<std::size_t>(i) < f.enum_labels.size())
        return f.enum_labels[static_cast<std::size_t>(i)];
      return i;
    case recording::FieldType::kUInt:
      return static_cast<uint64_t>(i);
    default:
      return i;
  }
}

}  // namespace

json row_json(const recording::TopicSchema& schema, const recording::Row& row) {
  json out = json::object();
  for (std::size_t k = 0; k < schema.fields.size() && k < row.size(); ++k)
    out[schema.fields[k].name] = value_json(schema.fields[k], row[k]);
  return out;
}

namespace {

json observation_json(const msg::Observation& o) {
  json out = {{"seq", o.seq},
              {"sample_time_ns", o.sample_time_ns},
              {"source_time_ns", o.source_time_ns},
              {"actuator_id", o.actuator_id},
              {"decimation_s", o.decimation_s},
              {"n_points", o.n_points},
              {"present", o.present}};
  json pts = json::array();
  const uint32_t n = std::min<uint32_t>(o.n_points, hasel_OBSERVATION_POINTS);
  for (uint32_t k = 0; k < n; ++k) {
    const msg::ObservedPoint& p = o.points[k];
    pts.push_back({{"sample_time_ns", p.sample_time_ns},
                   {"q_ref_m", p.q_ref_m},
                   {"q_m", p.q_m},
                   {"v_cmd_V", p.v_cmd_V},
                   {"v_monitor_V", p.v_monitor_V},
                   {"i_A", p.i_A}});
  }
  out["points"] = std::move(pts);
  const auto add = [&](uint32_t bit, const char* key, std::size_t topic, const void* s) {
    if (o.present & bit) out[key] = sample_json(topic, s);
  };
  add(hasel_OBS_REFERENCE, "reference", dds::topic_index<msg::Reference>(), &o.reference);
  add(hasel_OBS_MEASUREMENT, "measurement", dds::topic_index<msg::Measurement>(), &o.measurement);
  add(hasel_OBS_VOLTAGE_COMMAND, "voltage_command", dds::topic_index<msg::VoltageCommand>(),
      &o.voltage_command);
  add(hasel_OBS_CONTROLLER_STATUS, "controller_status", dds::topic_index<msg::ControllerStatus>(),
      &o.controller_status);
  add(hasel_OBS_AMPLIFIER_STATUS, "amplifier_status", dds::topic_index<msg::AmplifierStatus>(),
      &o.amplifier_status);
  return out;
}

// The names a user may type for a topic: full, without "hasel/", last part, type name.
bool names_topic(const std::string& n, std::string_view name, std::string_view type_name) {
  const std::string full = lower(name);                       // hasel/eng/measurement
  const std::string mid = full.substr(full.find('/') + 1);    // eng/measurement
  const std::string leaf = full.substr(full.rfind('/') + 1);  // measurement
  std::string type = lower(type_name);                        // hasel::measurement
  type = type.substr(type.rfind(':') + 1);
  return n == full || n == mid || n == leaf || n == type;
}

}  // namespace

json sample_json(std::size_t topic_index, const void* sample) {
  if (topic_index == kObservationTopic)
    return observation_json(*static_cast<const msg::Observation*>(sample));
  const auto& schemas = recording::rig_topic_schemas();
  if (topic_index >= schemas.size())
    throw std::out_of_range("sample_json: topic index " + std::to_string(topic_index));
  return row_json(schemas[topic_index], recording::encode_rig_sample(topic_index, sample));
}

namespace {

const dds::TopicInfo& info_of(std::size_t topic_index) {
  if (topic_index >= dds::kPublishedTopics.size())
    throw std::out_of_range("topic index " + std::to_string(topic_index));
  return dds::kPublishedTopics[topic_index];
}

}  // namespace

std::optional<std::size_t> find_topic(std::string_view name) {
  const std::string n = lower(name);
  for (std::size_t i = 0; i < dds::kPublishedTopics.size(); ++i) {
    if (names_topic(n, dds::kPublishedTopics[i].name, dds::kPublishedTopics[i].type_name)) return i;
  }
  return std::nullopt;
}

std::size_t require_topic(std::string_view name) {
  if (auto i = find_topic(name)) return *i;
  std::string known;
  for (const dds::TopicInfo& t : dds::kPublishedTopics)
    known += std::string(known.empty() ? "" : ", ") + std::string(t.name);
  throw std::invalid_argument("unknown topic '" + std::string(name) + "' (known: " + known + ")");
}

std::string_view topic_name(std::size_t topic_index) { return info_of(topic_index).name; }
std::string_view topic_type_name(std::size_t topic_index) { return info_of(topic_index).type_name; }
bool topic_per_actuator(std::size_t topic_index) { return info_of(topic_index).per_actuator; }

}  // namespace hasel::observe
