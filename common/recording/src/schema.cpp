#include "hasel/recording/schema.hpp"

#include <cctype>
#include <utility>

namespace hasel::recording {

std::string_view field_type_name(FieldType t) {
  switch (t) {
    case FieldType::kInt:
      return "int";
    case FieldType::kUInt:
      return "uint";
    case FieldType::kReal:
      return "real";
    case FieldType::kBool:
      return "bool";
    case FieldType::kEnum:
      return "enum";
    case FieldType::kText:
      return "text";
  }
  return "?";
}

std::string_view sql_type(FieldType t) {
  switch (t) {
    case FieldType::kReal:
      return "REAL";
    case FieldType::kText:
      return "TEXT";
    default:
      return "INTEGER";
  }
}

FieldType field_type_from_name(std::string_view name) {
  for (FieldType t : {FieldType::kInt, FieldType::kUInt, FieldType::kReal, FieldType::kBool,
                      FieldType::kEnum, FieldType::kText}) {
    if (field_type_name(t) == name) return t;
  }
  throw RecordingError("unknown field type '" + std::string(name) + "'");
}

int TopicSchema::field_index(std::string_view name) const {
  for (size_t i = 0; i < fields.size(); ++i) {
    if (fields[i].name == name) return static_cast<int>(i);
  }
  return -1;
}

std::string table_name_for(std::string_view topic) {
  constexpr std::string_view prefix = "hasel/";
  if (topic.substr(0, prefix.size()) == prefix) topic.remove_prefix(prefix.size());
  std::string out;
  for (char c : topic) out += (std::isalnum(static_cast<unsigned char>(c)) || c == '_') ? c : '_';
  if (out.empty() || std::isdigit(static_cast<unsigned char>(out[0]))) out = "t_" + out;
  return out;
}

std::string unit_from_name(std::string_view n) {
  // Longest suffixes first.
  static const std::pair<std::string_view, std::string_view> k[] = {
      {"_kgmps", "kg*m/s"}, {"_mps2", "m/s^2"}, {"_mps", "m/s"}, {"_ns", "ns"},
      {"_kg", "kg"},        {"_V", "V"},        {"_A", "A"},     {"_m", "m"},
      {"_C", "C"},          {"_J", "J"},        {"_s", "s"},
  };
  for (const auto& [suffix, unit] : k) {
    if (n.size() > suffix.size() && n.substr(n.size() - suffix.size()) == suffix) {
      return std::string(unit);
    }
  }
  return "";
}

}  // namespace hasel::recording
