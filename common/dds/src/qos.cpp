#include "hasel/dds/qos.hpp"

#include <sstream>

#include "hasel/dds/error.hpp"

namespace hasel::dds {

Qos& Qos::best_effort() {
  reliability_ = ReliabilityPolicy{Reliability::kBestEffort, Duration{0}};
  return *this;
}

Qos& Qos::reliable(Duration max_blocking_time) {
  reliability_ = ReliabilityPolicy{Reliability::kReliable, max_blocking_time};
  return *this;
}

Qos& Qos::keep_last(int32_t depth) {
  if (depth < 1) throw Error(DDS_RETCODE_BAD_PARAMETER, "Qos::keep_last", "depth must be >= 1");
  history_ = HistoryPolicy{History::kKeepLast, depth};
  return *this;
}

Qos& Qos::keep_all() {
  history_ = HistoryPolicy{History::kKeepAll, 1};
  return *this;
}

Qos& Qos::volatile_durability() {
  durability_ = Durability::kVolatile;
  return *this;
}

Qos& Qos::transient_local() {
  durability_ = Durability::kTransientLocal;
  return *this;
}

Qos& Qos::latency_budget(Duration d) {
  latency_budget_ = d;
  return *this;
}

Qos& Qos::deadline(Duration d) {
  deadline_ = d;
  return *this;
}

Qos& Qos::partition(std::string name) { return partitions({std::move(name)}); }

Qos& Qos::partitions(std::vector<std::string> names) {
  partitions_ = std::move(names);
  return *this;
}

Qos& Qos::liveliness(Liveliness kind, Duration lease_duration) {
  liveliness_ = LivelinessPolicy{kind, lease_duration};
  return *this;
}

Qos& Qos::user_data(std::string bytes) {
  user_data_ = std::move(bytes);
  return *this;
}

Qos Qos::merged_with(const Qos& o) const {
  Qos r = *this;
  if (o.user_data_) r.user_data_ = o.user_data_;
  if (o.reliability_) r.reliability_ = o.reliability_;
  if (o.history_) r.history_ = o.history_;
  if (o.durability_) r.durability_ = o.durability_;
  if (o.latency_budget_) r.latency_budget_ = o.latency_budget_;
  if (o.deadline_) r.deadline_ = o.deadline_;
  if (o.partitions_) r.partitions_ = o.partitions_;
  if (o.liveliness_) r.liveliness_ = o.liveliness_;
  return r;
}

UniqueQos Qos::to_c() const {
  UniqueQos q(dds_create_qos());
  if (!q) throw Error(DDS_RETCODE_OUT_OF_RESOURCES, "dds_create_qos");
  if (reliability_) {
    dds_qset_reliability(q.get(),
                         reliability_->kind == Reliability::kReliable ? DDS_RELIABILITY_RELIABLE
                                                                      : DDS_RELIABILITY_BEST_EFFORT,
                         reliability_->max_blocking_time.count());
  }
  if (history_) {
    dds_qset_history(
        q.get(), history_->kind == History::kKeepAll ? DDS_HISTORY_KEEP_ALL : DDS_HISTORY_KEEP_LAST,
        history_->depth);
  }
  if (durability_) {
    dds_qset_durability(q.get(), *durability_ == Durability::kTransientLocal
                                     ? DDS_DURABILITY_TRANSIENT_LOCAL
                                     : DDS_DURABILITY_VOLATILE);
  }
  if (latency_budget_) dds_qset_latency_budget(q.get(), latency_budget_->count());
  if (deadline_) dds_qset_deadline(q.get(), deadline_->count());
  if (partitions_) {
    std::vector<const char*> names;
    names.reserve(partitions_->size());
    for (const auto& p : *partitions_) names.push_back(p.c_str());
    dds_qset_partition(q.get(), static_cast<uint32_t>(names.size()),
                       names.empty() ? nullptr : names.data());
  }
  if (liveliness_) {
    dds_liveliness_kind_t k = DDS_LIVELINESS_AUTOMATIC;
    if (liveliness_->kind == Liveliness::kManualByParticipant) {
      k = DDS_LIVELINESS_MANUAL_BY_PARTICIPANT;
    } else if (liveliness_->kind == Liveliness::kManualByTopic) {
      k = DDS_LIVELINESS_MANUAL_BY_TOPIC;
    }
    dds_qset_liveliness(q.get(), k, liveliness_->lease_duration.count());
  }
  if (user_data_) dds_qset_userdata(q.get(), user_data_->data(), user_data_->size());
  return q;
}

Qos Qos::from_c(const dds_qos_t* q) {
  Qos r;
  if (q == nullptr) return r;
  {
    dds_reliability_kind_t k;
    dds_duration_t blocking = 0;
    if (dds_qget_reliability(q, &k, &blocking)) {
      r.reliability_ = ReliabilityPolicy{
          k == DDS_RELIABILITY_RELIABLE ? Reliability::kReliable : Reliability::kBestEffort,
          Duration{blocking}};
    }
  }
  {
    dds_history_kind_t k;
    int32_t depth = 1;
    if (dds_qget_history(q, &k, &depth)) {
      r.history_ = HistoryPolicy{k == DDS_HISTORY_KEEP_ALL ? History::kKeepAll : History::kKeepLast,
                                 k == DDS_HISTORY_KEEP_ALL ? 1 : depth};
    }
  }
  {
    dds_durability_kind_t k;
    if (dds_qget_durability(q, &k)) {
      // TRANSIENT/PERSISTENT need a durability service we never run; report them as the
      // closest kind we model rather than failing.
      r.durability_ =
          k == DDS_DURABILITY_VOLATILE ? Durability::kVolatile : Durability::kTransientLocal;
    }
  }
  {
    dds_duration_t d;
    if (dds_qget_latency_budget(q, &d)) r.latency_budget_ = Duration{d};
    if (dds_qget_deadline(q, &d)) r.deadline_ = Duration{d};
  }
  {
    uint32_t n = 0;
    char** ps = nullptr;
    if (dds_qget_partition(q, &n, &ps)) {
      std::vector<std::string> names;
      for (uint32_t i = 0; i < n; ++i) {
        names.emplace_back(ps[i]);
        dds_free(ps[i]);
      }
      dds_free(ps);
      r.partitions_ = std::move(names);
    }
  }
  {
    dds_liveliness_kind_t k;
    dds_duration_t lease;
    if (dds_qget_liveliness(q, &k, &lease)) {
      Liveliness kind = Liveliness::kAutomatic;
      if (k == DDS_LIVELINESS_MANUAL_BY_PARTICIPANT) kind = Liveliness::kManualByParticipant;
      if (k == DDS_LIVELINESS_MANUAL_BY_TOPIC) kind = Liveliness::kManualByTopic;
      r.liveliness_ = LivelinessPolicy{kind, Duration{lease}};
    }
  }
  {
    void* value = nullptr;
    size_t size = 0;
    if (dds_qget_userdata(q, &value, &size)) {
      r.user_data_ = std::string(static_cast<const char*>(value), size);
      dds_free(value);
    }
  }
  return r;
}

Qos Qos::of(dds_entity_t entity) {
  UniqueQos q(dds_create_qos());
  if (!q) throw Error(DDS_RETCODE_OUT_OF_RESOURCES, "dds_create_qos");
  check(dds_get_qos(entity, q.get()), "dds_get_qos");
  return from_c(q.get());
}

bool Qos::operator==(const Qos& o) const {
  return reliability_ == o.reliability_ && history_ == o.history_ && durability_ == o.durability_ &&
         latency_budget_ == o.latency_budget_ && deadline_ == o.deadline_ &&
         partitions_ == o.partitions_ && liveliness_ == o.liveliness_ && user_data_ == o.user_data_;
}

namespace {

std::string fmt(Duration d) {
  if (d == kInfinite) return "inf";
  auto ns = d.count();
  if (ns % 1000000 == 0) return std::to_string(ns / 1000000) + "ms";
  if (ns % 1000 == 0) return std::to_string(ns / 1000) + "us";
  return std::to_string(ns) + "ns";
}

}  // namespace

std::string Qos::to_string() const {
  std::ostringstream s;
  const char* sep = "";
  auto next = [&]() -> std::ostringstream& {
    s << sep;
    sep = " ";
    return s;
  };
  if (reliability_) {
    if (reliability_->kind == Reliability::kReliable) {
      next() << "reliable(" << fmt(reliability_->max_blocking_time) << ")";
    } else {
      next() << "best_effort";
    }
  }
  if (history_) {
    if (history_->kind == History::kKeepAll) {
      next() << "keep_all";
    } else {
      next() << "keep_last(" << history_->depth << ")";
    }
  }
  if (durability_) {
    next() << (*durability_ == Durability::kTransientLocal ? "transient_local" : "volatile");
  }
  if (latency_budget_) next() << "latency_budget(" << fmt(*latency_budget_) << ")";
  if (deadline_) next() << "deadline(" << fmt(*deadline_) << ")";
  if (partitions_) {
    next() << "partitions(";
    for (size_t i = 0; i < partitions_->size(); ++i) s << (i ? "," : "") << (*partitions_)[i];
    s << ")";
  }
  if (liveliness_) {
    static const char* kNames[] = {"automatic", "manual_by_participant", "manual_by_topic"};
    next() << "liveliness(" << kNames[static_cast<int>(liveliness_->kind)] << ","
           << fmt(liveliness_->lease_duration) << ")";
  }
  return s.str();
}

}  // namespace hasel::dds
