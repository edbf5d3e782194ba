#pragma once

#include <dds/dds.h>

#include <chrono>
#include <cstdint>
#include <thread>

#include "hasel/dds/domain_participant.hpp"
#include "hasel/dds/entity.hpp"
#include "hasel/dds/error.hpp"
#include "hasel/dds/qos.hpp"
#include "hasel/dds/topic.hpp"

namespace hasel::dds {

template <typename T>
class DataWriter : public Entity {
 public:
  // Default QoS: the topic's profile (TopicTraits<T>::profile), default partition. For a
  // deployment partition pass topic_qos<T>("sim") or profile.partition(...).
  DataWriter(const DomainParticipant& participant, const Topic<T>& topic,
             const Qos& qos = qos_for(TopicTraits<T>::profile))
      : Entity(create(participant.handle(), topic, qos), &participant), name_(topic.name()) {}

  DataWriter(const Publisher& publisher, const Topic<T>& topic,
             const Qos& qos = qos_for(TopicTraits<T>::profile))
      : Entity(create(publisher.handle(), topic, qos), &publisher), name_(topic.name()) {}

  void write(const T& sample) { check(dds_write(handle(), &sample), "dds_write", name_); }

  // With an explicit source timestamp (ns since the epoch of the run's clock), which readers
  // see in SampleInfo::source_timestamp_ns.
  void write(const T& sample, int64_t source_timestamp_ns) {
    check(dds_write_ts(handle(), &sample, source_timestamp_ns), "dds_write_ts", name_);
  }

  // Instance lifecycle (keyed topics): readers see an invalid sample with instance state
  // NOT_ALIVE_DISPOSED / NOT_ALIVE_NO_WRITERS.
  void dispose(const T& key_sample) {
    check(dds_dispose(handle(), &key_sample), "dds_dispose", name_);
  }
  void unregister_instance(const T& key_sample) {
    check(dds_unregister_instance(handle(), &key_sample), "dds_unregister_instance", name_);
  }

  // Number of currently matched readers.
  uint32_t matched_readers() const {
    dds_publication_matched_status_t st{};
    check(dds_get_publication_matched_status(handle(), &st), "dds_get_publication_matched_status",
          name_);
    return st.current_count;
  }

  // Polls until at least `count` readers match; false on timeout. Useful before the first
  // best-effort write, which would otherwise go nowhere while discovery is still running.
  bool wait_for_readers(uint32_t count, Duration timeout) const {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    while (matched_readers() < count) {
      if (std::chrono::steady_clock::now() >= deadline) return false;
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
    return true;
  }

  const std::string& topic_name() const noexcept { return name_; }

 private:
  static dds_entity_t create(dds_entity_t parent, const Topic<T>& topic, const Qos& qos) {
    return check(dds_create_writer(parent, topic.handle(), qos.to_c().get(), nullptr),
                 "dds_create_writer", topic.name());
  }

  std::string name_;
};

}  // namespace hasel::dds
