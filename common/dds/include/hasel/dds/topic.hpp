#pragma once

#include <dds/dds.h>

#include <string>
#include <string_view>
#include <type_traits>

#include "hasel/dds/domain_participant.hpp"
#include "hasel/dds/entity.hpp"
#include "hasel/dds/error.hpp"
#include "hasel/dds/topics.hpp"

namespace hasel::dds {

// Typed topic. The name comes from TopicTraits<T>, so it is spelled in topics.hpp only;
// the explicit-name constructor exists for tools and tests that need an isolated topic.
template <typename T>
class Topic : public Entity {
  static_assert(HasTopicTraits<T>::value, "T is not a hasel topic type (see topics.hpp)");
  // Samples are copied out of Cyclone's loans by value; that is only correct for types with
  // no pointers (idl/hasel.idl uses bounded strings for this reason).
  static_assert(std::is_trivially_copyable_v<T>, "topic types must be trivially copyable");

 public:
  explicit Topic(const DomainParticipant& participant) : Topic(participant, TopicTraits<T>::name) {}

  Topic(const DomainParticipant& participant, std::string_view name)
      : Entity(check(dds_create_topic(participant.handle(), TopicTraits<T>::descriptor(),
                                      std::string(name).c_str(), nullptr, nullptr),
                     "dds_create_topic", name),
               &participant),
        name_(name) {}

  const std::string& name() const noexcept { return name_; }

 private:
  std::string name_;
};

}  // namespace hasel::dds
