// Waiting in a thread: a WaitSet blocks a service thread until data arrives on one of its
// ReadConditions, a GuardCondition (e.g. shutdown) is triggered, or a timeout elapses. The
// other way in is the reader's data-available listener (DataReader::on_data_available),
// which runs on Cyclone's delivery thread without waking anyone.
#pragma once

#include <dds/dds.h>

#include <algorithm>
#include <cstddef>
#include <vector>

#include "hasel/dds/data_reader.hpp"
#include "hasel/dds/domain_participant.hpp"
#include "hasel/dds/entity.hpp"
#include "hasel/dds/error.hpp"
#include "hasel/dds/qos.hpp"

namespace hasel::dds {

// A condition set by application code, typically "stop now". trigger() may be called from any
// thread (not from a signal handler: it takes a lock; let the handler set a flag or write to
// a pipe and trigger from a thread).
class GuardCondition : public Entity {
 public:
  explicit GuardCondition(const DomainParticipant& participant)
      : Entity(check(dds_create_guardcondition(participant.handle()), "dds_create_guardcondition"),
               &participant) {}

  void trigger() { check(dds_set_guardcondition(handle(), true), "dds_set_guardcondition"); }
  void reset_trigger() { check(dds_set_guardcondition(handle(), false), "dds_set_guardcondition"); }
  bool triggered() const {
    bool t = false;
    check(dds_read_guardcondition(handle(), &t), "dds_read_guardcondition");
    return t;
  }
};

// Triggered while the reader holds samples matching `mask`. The default (not-yet-read
// samples of any view/instance state) suits both take()- and read()-based consumers: a
// read() marks samples read, so the condition does not keep firing on old data.
class ReadCondition : public Entity {
 public:
  static constexpr uint32_t kNotRead =
      DDS_NOT_READ_SAMPLE_STATE | DDS_ANY_VIEW_STATE | DDS_ANY_INSTANCE_STATE;

  template <typename T>
  explicit ReadCondition(const DataReader<T>& reader, uint32_t mask = kNotRead)
      : Entity(check(dds_create_readcondition(reader.handle(), mask), "dds_create_readcondition",
                     reader.topic_name()),
               &reader) {}
};

// Which attached conditions fired. Empty after a timeout.
class WaitResult {
 public:
  explicit WaitResult(std::vector<dds_entity_t> handles) : handles_(std::move(handles)) {}
  bool contains(const Entity& condition) const {
    return std::find(handles_.begin(), handles_.end(), condition.handle()) != handles_.end();
  }
  bool empty() const noexcept { return handles_.empty(); }
  size_t size() const noexcept { return handles_.size(); }
  const std::vector<dds_entity_t>& handles() const noexcept { return handles_; }

 private:
  std::vector<dds_entity_t> handles_;
};

class WaitSet : public Entity {
 public:
  explicit WaitSet(const DomainParticipant& participant)
      : Entity(check(dds_create_waitset(participant.handle()), "dds_create_waitset"),
               &participant) {}

  // Attaches a condition (GuardCondition, ReadCondition or any Cyclone entity whose status
  // condition should wake the waitset). The condition must outlive its attachment.
  void attach(const Entity& condition) {
    check(dds_waitset_attach(handle(), condition.handle(),
                             static_cast<dds_attach_t>(condition.handle())),
          "dds_waitset_attach");
    ++attached_;
  }

  void detach(const Entity& condition) {
    check(dds_waitset_detach(handle(), condition.handle()), "dds_waitset_detach");
    if (attached_ > 0) --attached_;
  }

  // Blocks until at least one attached condition is triggered or `timeout` elapses.
  WaitResult wait(Duration timeout) {
    std::vector<dds_attach_t> xs(std::max<size_t>(attached_, 1));
    const dds_return_t n = check(dds_waitset_wait(handle(), xs.data(), xs.size(), timeout.count()),
                                 "dds_waitset_wait");
    std::vector<dds_entity_t> fired;
    for (size_t i = 0; i < std::min(static_cast<size_t>(n), xs.size()); ++i) {
      fired.push_back(static_cast<dds_entity_t>(xs[i]));
    }
    return WaitResult(std::move(fired));
  }

 private:
  size_t attached_ = 0;
};

}  // namespace hasel::dds
