// The self-describing part of a recording: which topics it holds and, per topic, the fields
// (name, SQL storage class, C type, unit, key flag, enum labels). Nothing here knows DDS; the
// rig's concrete list is in rig_topics.hpp.
#pragma once

#include <cstdint>
#include <stdexcept>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

namespace hasel::recording {

class RecordingError : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// How a field is stored. kInt/kUInt/kBool/kEnum -> INTEGER, kReal -> REAL, kText -> TEXT.
enum class FieldType { kInt, kUInt, kReal, kBool, kEnum, kText };

std::string_view field_type_name(FieldType t);  // "int", "uint", "real", "bool", "enum", "text"
std::string_view sql_type(FieldType t);         // "INTEGER", "REAL", "TEXT"
FieldType field_type_from_name(std::string_view name);  // throws RecordingError

struct FieldDef {
  std::string name;
  FieldType type = FieldType::kReal;
  std::string c_type;  // e.g. "uint64", "double", "char[256]", "hasel_ControllerMode"
  std::string unit;    // "" when dimensionless / not physical (see unit_from_name)
  bool key = false;    // DDS @key
  std::vector<std::string> enum_labels;  // kEnum: label of value i
};

struct TopicSchema {
  std::string topic;      // DDS topic name, e.g. "hasel/eng/measurement"
  std::string type_name;  // e.g. "hasel::Measurement"
  std::string table;      // SQLite table of its samples (table_name_for(topic))
  std::string profile;    // QoS profile name
  std::string layer;      // "device", "engineering", "simulation", "system"
  bool per_actuator = false;
  std::vector<FieldDef> fields;

  // Index of a field; -1 if absent.
  int field_index(std::string_view name) const;
};

// One value per field, in field order.
using Value = std::variant<std::monostate, int64_t, double, std::string>;
using Row = std::vector<Value>;

// "hasel/eng/measurement" -> "eng_measurement" (leading "hasel/" dropped, other non
// [A-Za-z0-9_] characters become '_').
std::string table_name_for(std::string_view topic);

// Unit from the rig's name-suffix convention: q_m -> "m", i_A -> "A", dq_ref_mps -> "m/s",
// p_kgmps -> "kg*m/s", sample_time_ns -> "ns", ...; "" if the name has no unit suffix.
std::string unit_from_name(std::string_view field_name);

// Extra columns the recorder adds to every sample table after the fields.
inline constexpr std::string_view kWriterColumn = "rx_writer";   // DDS publication handle
inline constexpr std::string_view kRxTimeColumn = "rx_time_ns";  // recorder CLOCK_REALTIME
// DDS partition the sample was read in: the deployment partition ("sim", "rig", "shadow") for
// device and simulation topics, "" for the others (the default partition).
inline constexpr std::string_view kPartitionColumn = "partition";

}  // namespace hasel::recording
