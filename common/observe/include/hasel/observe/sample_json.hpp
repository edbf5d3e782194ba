// Any rig sample as JSON, generically from the recording schemas (recording/rig_topics.hpp):
// one key per IDL field, numbers as numbers (64-bit integers exact), enums as their label,
// strings as strings. Also finds a topic from the short names a user types, the derived
// Observation topic (hasel/observe/actuator, index kObservationTopic) included.
#pragma once

#include <cstddef>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <string_view>

#include "hasel/recording/schema.hpp"

namespace hasel::observe {

// `sample` points to the hasel_<Type> of rig topic `topic_index` (index in dds::kAllTopics), or
// to a hasel_Observation for kObservationTopic: its header fields, `points` (the n_points
// valid ones, each an object) and the latest samples whose `present` bit is set, each as the
// JSON of its own topic under reference / measurement / voltage_command / controller_status /
// amplifier_status.
nlohmann::json sample_json(std::size_t topic_index, const void* sample);
// One row of a recording (fields in schema order) as the same JSON.
nlohmann::json row_json(const recording::TopicSchema& schema, const recording::Row& row);

// "hasel/eng/measurement", "eng/measurement", "measurement" or the type "Measurement"
// (case-insensitive) -> its index in dds::kPublishedTopics, every topic the rig publishes (the
// rig topics at their index in dds::kAllTopics; "hasel/observe/actuator", "observe/actuator" or
// "Observation" -> kObservationTopic); nullopt if none matches.
std::optional<std::size_t> find_topic(std::string_view name);
// The same, throwing std::invalid_argument that lists the known topics.
std::size_t require_topic(std::string_view name);

// Name, type name and keying of a topic index of find_topic (kObservationTopic included).
std::string_view topic_name(std::size_t topic_index);
std::string_view topic_type_name(std::size_t topic_index);
bool topic_per_actuator(std::size_t topic_index);

}  // namespace hasel::observe
