// The rig's topics as recording schemas, and the conversion of a raw sample (bytes of the
// idlc-generated struct) into a generic Row. Declared without DDS types; the order of the
// schemas is the order of hasel::dds::kAllTopics (index i here == index i there).
#pragma once

#include <cstddef>
#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "hasel/recording/schema.hpp"

namespace hasel::recording {

const std::vector<TopicSchema>& rig_topic_schemas();
std::optional<size_t> rig_topic_index(std::string_view topic);
std::size_t rig_sample_size(size_t topic_index);

// `sample` points to a hasel_<Type> of topic `topic_index`.
Row encode_rig_sample(size_t topic_index, const void* sample);
// The inverse: fills the hasel_<Type> at `sample` (rig_sample_size bytes) from a row in field
// order (e.g. read back from a recording, for replay). Throws RecordingError on a short row or
// a value of the wrong kind.
void decode_rig_row(size_t topic_index, const Row& row, void* sample);
// Instance key as text: "actuator_id=3", "service=ctl-1", "run_id=r1,service=sim", "".
std::string rig_instance_key(size_t topic_index, const void* sample);
uint64_t rig_seq(const void* sample);  // every rig type starts with uint64 seq

}  // namespace hasel::recording
