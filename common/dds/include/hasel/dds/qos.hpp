// QoS as a value type. A Qos holds only the policies that were set explicitly; everything else
// is left to Cyclone's defaults (or to the topic/publisher QoS it is merged into), so profiles
// can be layered: profiles::control_stream().partition("sim").
#pragma once

#include <dds/dds.h>

#include <chrono>
#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

namespace hasel::dds {

using Duration = std::chrono::nanoseconds;
// Same bit pattern as DDS_INFINITY, so it round-trips through the C API unchanged.
inline constexpr Duration kInfinite = Duration::max();
static_assert(Duration::max().count() == DDS_INFINITY);

enum class Reliability { kBestEffort, kReliable };
enum class History { kKeepLast, kKeepAll };
// Only the kinds Cyclone implements without an external durability service.
enum class Durability { kVolatile, kTransientLocal };
enum class Liveliness { kAutomatic, kManualByParticipant, kManualByTopic };

struct ReliabilityPolicy {
  Reliability kind = Reliability::kBestEffort;
  Duration max_blocking_time{0};  // how long a reliable write may block on a full history
  bool operator==(const ReliabilityPolicy& o) const {
    return kind == o.kind && max_blocking_time == o.max_blocking_time;
  }
};

struct HistoryPolicy {
  History kind = History::kKeepLast;
  int32_t depth = 1;  // meaningful for kKeepLast only
  bool operator==(const HistoryPolicy& o) const {
    return kind == o.kind && (kind == History::kKeepAll || depth == o.depth);
  }
};

struct LivelinessPolicy {
  Liveliness kind = Liveliness::kAutomatic;
  Duration lease_duration = kInfinite;
  bool operator==(const LivelinessPolicy& o) const {
    return kind == o.kind && lease_duration == o.lease_duration;
  }
};

struct QosDeleter {
  void operator()(dds_qos_t* q) const noexcept { dds_delete_qos(q); }
};
using UniqueQos = std::unique_ptr<dds_qos_t, QosDeleter>;

class Qos {
 public:
  // Cyclone's default max_blocking_time for reliable writers.
  static constexpr Duration kDefaultMaxBlocking = std::chrono::milliseconds(100);

  // --- builder: each returns *this so calls chain -----------------------------------------
  Qos& best_effort();
  Qos& reliable(Duration max_blocking_time = kDefaultMaxBlocking);
  Qos& keep_last(int32_t depth);
  Qos& keep_all();
  Qos& volatile_durability();
  Qos& transient_local();
  Qos& latency_budget(Duration d);
  Qos& deadline(Duration d);
  Qos& partition(std::string name);                 // replaces any partition list
  Qos& partitions(std::vector<std::string> names);  // empty list = the default partition
  Qos& liveliness(Liveliness kind, Duration lease_duration = kInfinite);
  // USER_DATA: bytes a remote reader sees in the matched publication's data (e.g. the role of
  // a writer; claimed, not proven: under DDS Security the permissions are the proof).
  Qos& user_data(std::string bytes);

  // --- accessors: std::nullopt when the policy is not set -----------------------------------
  const std::optional<ReliabilityPolicy>& reliability() const { return reliability_; }
  const std::optional<HistoryPolicy>& history() const { return history_; }
  const std::optional<Durability>& durability() const { return durability_; }
  const std::optional<Duration>& latency_budget() const { return latency_budget_; }
  const std::optional<Duration>& deadline() const { return deadline_; }
  const std::optional<std::vector<std::string>>& partitions() const { return partitions_; }
  const std::optional<LivelinessPolicy>& liveliness() const { return liveliness_; }
  const std::optional<std::string>& user_data() const { return user_data_; }

  // A copy of *this where every policy set in `overrides` replaces ours.
  Qos merged_with(const Qos& overrides) const;

  // --- C interop --------------------------------------------------------------------------
  UniqueQos to_c() const;
  // Reads the policies this class models from a C QoS object (others are ignored).
  static Qos from_c(const dds_qos_t* qos);
  // The QoS an entity actually has (dds_get_qos). Note Cyclone stores partitions on the
  // publisher/subscriber, so a writer's partitions are in Qos::of(dds_get_parent(writer)).
  static Qos of(dds_entity_t entity);

  bool operator==(const Qos& o) const;
  bool operator!=(const Qos& o) const { return !(*this == o); }

  // Compact human-readable form for logs, e.g. "reliable(100ms) keep_last(1) transient_local".
  std::string to_string() const;

 private:
  std::optional<ReliabilityPolicy> reliability_;
  std::optional<HistoryPolicy> history_;
  std::optional<Durability> durability_;
  std::optional<Duration> latency_budget_;
  std::optional<Duration> deadline_;
  std::optional<std::vector<std::string>> partitions_;
  std::optional<LivelinessPolicy> liveliness_;
  std::optional<std::string> user_data_;
};

}  // namespace hasel::dds
