#include "hasel/observe/sample_json.hpp"

#include <algorithm>
#include <cctype>
#include <stdexcept>

#include "hasel/dds/topics.hpp"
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

json sample_json(std::size_t topic_index, const void* sample) {
  const auto& schemas = recording::rig_topic_schemas();
  if (topic_index >= schemas.size())
    throw std::out_of_range("sample_json: topic index " + std::to_string(topic_index));
  return row_json(schemas[topic_index], recording::encode_rig_sample(topic_index, sample));
}

std::optional<std::size_t> find_topic(std::string_view name) {
  const std::string n = lower(name);
  for (std::size_t i = 0; i < std::size(dds::kAllTopics); ++i) {
    const auto& t = dds::kAllTopics[i];
    const std::string full = lower(t.name);                     // hasel/eng/measurement
    const std::string mid = full.substr(full.find('/') + 1);    // eng/measurement
    const std::string leaf = full.substr(full.rfind('/') + 1);  // measurement
    std::string type = lower(t.type_name);                      // hasel::measurement
    type = type.substr(type.rfind(':') + 1);
    if (n == full || n == mid || n == leaf || n == type) return i;
  }
  return std::nullopt;
}

std::size_t require_topic(std::string_view name) {
  if (auto i = find_topic(name)) return *i;
  std::string known;
  for (const auto& t : dds::kAllTopics)
    known += std::string(known.empty() ? "" : ", ") + std::string(t.name);
  throw std::invalid_argument("unknown topic '" + std::string(name) + "' (known: " + known + ")");
}

}  // namespace hasel::observe
