// Hand-written field list of every rig topic type (idl/hasel.idl), bound to the generated C
// structs with offsetof. A new IDL field needs a line here (the test RigTopics.* checks that
// every topic of kAllTopics is listed, in order, and that offsets stay inside the struct).
#include "hasel/recording/rig_topics.hpp"

#include <cstddef>
#include <cstring>

#include "hasel/dds/strings.hpp"
#include "hasel/dds/topics.hpp"

namespace hasel::recording {
namespace {

namespace m = hasel::msg;
using hasel::dds::kAllTopics;

enum class Raw { kU64, kI64, kU32, kI32, kF64, kBool, kEnum, kStr };

struct Binding {
  const char* name;
  Raw raw;
  size_t offset;
  size_t size;
  bool key;
  std::vector<std::string> labels;
};

struct TypeBinding {
  std::vector<Binding> fields;
};

template <typename T>
constexpr Raw raw_of() {
  if constexpr (std::is_same_v<T, uint64_t>)
    return Raw::kU64;
  else if constexpr (std::is_same_v<T, int64_t>)
    return Raw::kI64;
  else if constexpr (std::is_same_v<T, uint32_t>)
    return Raw::kU32;
  else if constexpr (std::is_same_v<T, int32_t>)
    return Raw::kI32;
  else if constexpr (std::is_same_v<T, double>)
    return Raw::kF64;
  else if constexpr (std::is_same_v<T, bool>)
    return Raw::kBool;
  else if constexpr (std::is_enum_v<T>)
    return Raw::kEnum;
  else if constexpr (std::is_array_v<T> && std::is_same_v<std::remove_extent_t<T>, char>)
    return Raw::kStr;
  else
    static_assert(sizeof(T) == 0, "unsupported field type");
}

template <typename T>
using MemberT = std::remove_cv_t<std::remove_reference_t<T>>;

#define FLD(S, f)                                                                      \
  Binding {                                                                            \
#f, raw_of < MemberT < decltype(S::f)>>(), offsetof(S, f), sizeof(S::f), false, {} \
  }
#define KEY(S, f)                                                                     \
  Binding {                                                                           \
#f, raw_of < MemberT < decltype(S::f)>>(), offsetof(S, f), sizeof(S::f), true, {} \
  }
#define ENUM(S, f, ...)                                                               \
  Binding {                                                                           \
#f, raw_of < MemberT < decltype(S::f)>>(), offsetof(S, f), sizeof(S::f), false, { \
      __VA_ARGS__                                                                     \
    }                                                                                 \
  }
#define HDR(S) FLD(S, seq), FLD(S, sample_time_ns), FLD(S, source_time_ns)

const std::vector<TypeBinding>& bindings() {
  static const std::vector<TypeBinding> k = {
      {{HDR(m::DacCommand), KEY(m::DacCommand, actuator_id), FLD(m::DacCommand, dac_V)}},
      {{HDR(m::AdcFrame), KEY(m::AdcFrame, actuator_id), FLD(m::AdcFrame, tick),
        FLD(m::AdcFrame, laser_V), FLD(m::AdcFrame, current_monitor_V),
        FLD(m::AdcFrame, voltage_monitor_V)}},
      {{HDR(m::Reference), KEY(m::Reference, actuator_id), FLD(m::Reference, q_ref_m),
        FLD(m::Reference, dq_ref_mps), FLD(m::Reference, ddq_ref_mps2)}},
      {{HDR(m::Measurement), KEY(m::Measurement, actuator_id), FLD(m::Measurement, q_m),
        FLD(m::Measurement, i_A), FLD(m::Measurement, v_monitor_V), FLD(m::Measurement, q_est_m),
        FLD(m::Measurement, p_est_kgmps), FLD(m::Measurement, Q_est_C),
        FLD(m::Measurement, flags)}},
      {{HDR(m::VoltageCommand), KEY(m::VoltageCommand, actuator_id),
        FLD(m::VoltageCommand, v_cmd_V)}},
      {{HDR(m::ControllerStatus), KEY(m::ControllerStatus, actuator_id),
        ENUM(m::ControllerStatus, mode, "CONTROLLER_OFF", "CONTROLLER_OPEN_LOOP",
             "CONTROLLER_CLOSED_LOOP", "CONTROLLER_HOLD", "CONTROLLER_FAULT"),
        FLD(m::ControllerStatus, integral_state), FLD(m::ControllerStatus, error_m),
        FLD(m::ControllerStatus, saturated), FLD(m::ControllerStatus, deadline_misses),
        FLD(m::ControllerStatus, latency_p50_ns), FLD(m::ControllerStatus, latency_p99_ns),
        FLD(m::ControllerStatus, latency_max_ns)}},
      {{HDR(m::AmplifierStatus), KEY(m::AmplifierStatus, actuator_id),
        ENUM(m::AmplifierStatus, state, "AMPLIFIER_INACTIVE", "AMPLIFIER_ACTIVE", "AMPLIFIER_ESTOP",
             "AMPLIFIER_WATCHDOG"),
        FLD(m::AmplifierStatus, output_V), FLD(m::AmplifierStatus, reason),
        FLD(m::AmplifierStatus, watchdog_trips)}},
      {{HDR(m::LoadEvent), KEY(m::LoadEvent, actuator_id), FLD(m::LoadEvent, apply_time_ns),
        FLD(m::LoadEvent, delta_mass_kg), FLD(m::LoadEvent, new_mass_kg)}},
      {{HDR(m::SimTruth), KEY(m::SimTruth, actuator_id), FLD(m::SimTruth, q_m),
        FLD(m::SimTruth, p_kgmps), FLD(m::SimTruth, Q_C), FLD(m::SimTruth, v_applied_V),
        FLD(m::SimTruth, i_A), FLD(m::SimTruth, H_J), FLD(m::SimTruth, load_mass_kg)}},
      {{HDR(m::ClockTick), FLD(m::ClockTick, tick), FLD(m::ClockTick, dt_ns)}},
      {{HDR(m::CycleDone), KEY(m::CycleDone, service), KEY(m::CycleDone, actuator_id),
        FLD(m::CycleDone, tick)}},
      {{HDR(m::Heartbeat), KEY(m::Heartbeat, service),
        ENUM(m::Heartbeat, state, "SERVICE_STARTING", "SERVICE_RUNNING", "SERVICE_DEGRADED",
             "SERVICE_STOPPING", "SERVICE_FAILED"),
        FLD(m::Heartbeat, pid), FLD(m::Heartbeat, uptime_ns)}},
      {{HDR(m::EStop), KEY(m::EStop, source), FLD(m::EStop, actuator_id), FLD(m::EStop, latched),
        FLD(m::EStop, reason)}},
      {{HDR(m::RunConfig), KEY(m::RunConfig, run_id), KEY(m::RunConfig, service),
        FLD(m::RunConfig, config_json)}},
  };
  return k;
}

#undef FLD
#undef KEY
#undef ENUM
#undef HDR

constexpr size_t kTopicCount = std::size(kAllTopics);

FieldType type_of(Raw r) {
  switch (r) {
    case Raw::kU64:
    case Raw::kU32:
      return FieldType::kUInt;
    case Raw::kI64:
    case Raw::kI32:
      return FieldType::kInt;
    case Raw::kF64:
      return FieldType::kReal;
    case Raw::kBool:
      return FieldType::kBool;
    case Raw::kEnum:
      return FieldType::kEnum;
    case Raw::kStr:
      return FieldType::kText;
  }
  return FieldType::kReal;
}

std::string c_type_of(const Binding& b) {
  switch (b.raw) {
    case Raw::kU64:
      return "uint64";
    case Raw::kI64:
      return "int64";
    case Raw::kU32:
      return "uint32";
    case Raw::kI32:
      return "int32";
    case Raw::kF64:
      return "double";
    case Raw::kBool:
      return "bool";
    case Raw::kEnum:
      return "enum";
    case Raw::kStr:
      return "char[" + std::to_string(b.size) + "]";
  }
  return "?";
}

std::string_view layer_name(hasel::dds::Layer l) {
  switch (l) {
    case hasel::dds::Layer::kDevice:
      return "device";
    case hasel::dds::Layer::kEngineering:
      return "engineering";
    case hasel::dds::Layer::kSimulation:
      return "simulation";
    case hasel::dds::Layer::kSystem:
      return "system";
  }
  return "?";
}

template <typename T>
T load(const void* sample, size_t offset) {
  T v;
  std::memcpy(&v, static_cast<const char*>(sample) + offset, sizeof v);
  return v;
}

Value decode(const Binding& b, const void* sample) {
  switch (b.raw) {
    case Raw::kU64:
      return static_cast<int64_t>(load<uint64_t>(sample, b.offset));
    case Raw::kI64:
      return load<int64_t>(sample, b.offset);
    case Raw::kU32:
      return static_cast<int64_t>(load<uint32_t>(sample, b.offset));
    case Raw::kI32:
      return static_cast<int64_t>(load<int32_t>(sample, b.offset));
    case Raw::kF64:
      return load<double>(sample, b.offset);
    case Raw::kBool:
      return static_cast<int64_t>(load<bool>(sample, b.offset) ? 1 : 0);
    case Raw::kEnum: {
      // idlc enums are C enums (int sized).
      static_assert(sizeof(hasel::msg::ControllerStatus::mode) == sizeof(int32_t));
      return static_cast<int64_t>(load<int32_t>(sample, b.offset));
    }
    case Raw::kStr: {
      const char* p = static_cast<const char*>(sample) + b.offset;
      return std::string(p, strnlen(p, b.size));
    }
  }
  return std::monostate{};
}

void check_index(size_t i) {
  if (i >= kTopicCount)
    throw RecordingError("rig topic index " + std::to_string(i) + " out of range");
}

}  // namespace

const std::vector<TopicSchema>& rig_topic_schemas() {
  static const std::vector<TopicSchema> k = [] {
    static_assert(std::size(kAllTopics) == 14, "update bindings() in rig_topics.cpp");
    if (bindings().size() != kTopicCount) throw RecordingError("rig_topics.cpp: binding count");
    std::vector<TopicSchema> out;
    for (size_t i = 0; i < kTopicCount; ++i) {
      const auto& info = kAllTopics[i];
      TopicSchema t;
      t.topic = std::string(info.name);
      t.type_name = std::string(info.type_name);
      t.table = table_name_for(info.name);
      t.profile = std::string(hasel::dds::profile_name(info.profile));
      t.layer = std::string(layer_name(info.layer));
      t.per_actuator = info.per_actuator;
      for (const Binding& b : bindings()[i].fields) {
        FieldDef f;
        f.name = b.name;
        f.type = type_of(b.raw);
        f.c_type = c_type_of(b);
        f.unit = unit_from_name(b.name);
        f.key = b.key;
        f.enum_labels = b.labels;
        t.fields.push_back(std::move(f));
      }
      out.push_back(std::move(t));
    }
    return out;
  }();
  return k;
}

std::optional<size_t> rig_topic_index(std::string_view topic) {
  for (size_t i = 0; i < kTopicCount; ++i) {
    if (kAllTopics[i].name == topic) return i;
  }
  return std::nullopt;
}

std::size_t rig_sample_size(size_t topic_index) {
  check_index(topic_index);
  return kAllTopics[topic_index].sample_size;
}

Row encode_rig_sample(size_t topic_index, const void* sample) {
  check_index(topic_index);
  const auto& fields = bindings()[topic_index].fields;
  Row row;
  row.reserve(fields.size());
  for (const Binding& b : fields) row.push_back(decode(b, sample));
  return row;
}

void decode_rig_row(size_t topic_index, const Row& row, void* sample) {
  check_index(topic_index);
  const auto& fields = bindings()[topic_index].fields;
  if (row.size() < fields.size())
    throw RecordingError(std::string(kAllTopics[topic_index].name) + ": row has " +
                         std::to_string(row.size()) + " values, " + std::to_string(fields.size()) +
                         " fields expected");
  std::memset(sample, 0, kAllTopics[topic_index].sample_size);
  char* base = static_cast<char*>(sample);
  for (size_t k = 0; k < fields.size(); ++k) {
    const Binding& b = fields[k];
    const Value& v = row[k];
    if (std::holds_alternative<std::monostate>(v)) continue;
    const auto as_int = [&]() -> int64_t {
      if (const auto* i = std::get_if<int64_t>(&v)) return *i;
      if (const auto* d = std::get_if<double>(&v)) return static_cast<int64_t>(*d);
      throw RecordingError(std::string(kAllTopics[topic_index].name) + "." + b.name +
                           ": text for a number");
    };
    const auto put = [&](auto x) { std::memcpy(base + b.offset, &x, sizeof x); };
    switch (b.raw) {
      case Raw::kU64:
        put(static_cast<uint64_t>(as_int()));
        break;
      case Raw::kI64:
        put(as_int());
        break;
      case Raw::kU32:
        put(static_cast<uint32_t>(as_int()));
        break;
      case Raw::kI32:
      case Raw::kEnum:
        put(static_cast<int32_t>(as_int()));
        break;
      case Raw::kBool:
        put(as_int() != 0);
        break;
      case Raw::kF64: {
        const auto* d = std::get_if<double>(&v);
        put(d != nullptr ? *d : static_cast<double>(as_int()));
        break;
      }
      case Raw::kStr: {
        const auto* s = std::get_if<std::string>(&v);
        if (s == nullptr || s->size() >= b.size)
          throw RecordingError(std::string(kAllTopics[topic_index].name) + "." + b.name +
                               ": not a string of at most " + std::to_string(b.size - 1) +
                               " bytes");
        std::memcpy(base + b.offset, s->data(), s->size());
        break;
      }
    }
  }
}

std::string rig_instance_key(size_t topic_index, const void* sample) {
  check_index(topic_index);
  std::string out;
  for (const Binding& b : bindings()[topic_index].fields) {
    if (!b.key) continue;
    if (!out.empty()) out += ",";
    out += b.name;
    out += "=";
    const Value v = decode(b, sample);
    if (const auto* s = std::get_if<std::string>(&v))
      out += *s;
    else if (const auto* x = std::get_if<int64_t>(&v))
      out += std::to_string(*x);
  }
  return out;
}

uint64_t rig_seq(const void* sample) { return load<uint64_t>(sample, 0); }

static_assert(offsetof(hasel::msg::Measurement, seq) == 0);
static_assert(offsetof(hasel::msg::RunConfig, seq) == 0);

}  // namespace hasel::recording
