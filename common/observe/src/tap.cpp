#include "hasel/observe/tap.hpp"

#include <algorithm>
#include <cstdlib>
#include <stdexcept>
#include <type_traits>

#include "hasel/dds/dds.hpp"
#include "hasel/dds/security.hpp"

namespace hasel::observe {

using namespace hasel::dds;

std::optional<SecurityFiles> observer_security(const std::string& dir) {
  if (!dir.empty()) return security_files(dir, kObserverIdentity);
  return security_from_env(kObserverIdentity);
}

DomainParticipant make_observer_participant(const TapOptions& o) {
  return make_rig_participant(static_cast<dds_domainid_t>(o.domain), o.tag, o.security,
                              o.extra_config_xml);
}

namespace {

struct AnyReader {
  virtual ~AnyReader() = default;
  virtual std::size_t poll(const std::function<void(const TapSample&)>& fn) = 0;
  virtual const Entity& condition() const = 0;
  virtual std::size_t matched() const = 0;
  std::size_t index = 0;
};

template <typename T>
struct TypedReader final : AnyReader {
  TypedReader(const DomainParticipant& p, std::size_t idx, std::string part)
      : partition(std::move(part)), topic(p), reader(p, topic, qos(partition)), ready(reader) {
    index = idx;
  }
  static Qos qos(const std::string& partition) {
    Qos q = observer_reader_qos(TopicTraits<T>::profile);
    if (!partition.empty()) q.partition(partition);
    return q;
  }
  std::size_t poll(const std::function<void(const TapSample&)>& fn) override {
    std::size_t n = 0;
    for (const Sample<T>& s : reader.take_with_info()) {
      if (!s.info.valid_data) continue;
      fn(TapSample{index, &s.data, s.info.source_timestamp_ns,
                   static_cast<int64_t>(s.info.publication_handle), partition});
      ++n;
    }
    return n;
  }
  const Entity& condition() const override { return ready; }
  std::size_t matched() const override { return reader.matched_writers(); }

  std::string partition;
  Topic<T> topic;
  DataReader<T> reader;
  ReadCondition ready;
};

template <typename... Ts>
std::vector<std::unique_ptr<AnyReader>> make_readers(const DomainParticipant& p,
                                                     const TapOptions& o) {
  static_assert(sizeof...(Ts) == std::size(kAllTopics), "add the new topic type to the Tap");
  std::vector<std::unique_ptr<AnyReader>> out;
  std::size_t idx = 0;
  const auto wanted = [&](std::size_t i) {
    if (o.topics.empty()) return true;
    for (std::size_t t : o.topics) {
      if (t == i) return true;
    }
    return false;
  };
  const auto add = [&](auto tag) {
    using T = typename decltype(tag)::type;
    const std::size_t i = idx++;
    if (!wanted(i)) return;
    if (TopicTraits<T>::name != kAllTopics[i].name) throw std::logic_error("Tap: topic order");
    if (partitioned_by_deployment(TopicTraits<T>::layer) && !o.partitions.empty()) {
      for (const std::string& part : o.partitions)
        out.push_back(std::make_unique<TypedReader<T>>(p, i, part));
    } else {
      out.push_back(std::make_unique<TypedReader<T>>(p, i, std::string()));
    }
  };
  (add(std::common_type<Ts>{}), ...);
  return out;
}

}  // namespace

struct Tap::Impl {
  explicit Impl(const TapOptions& o)
      : pp(make_observer_participant(o)),
        readers(make_readers<msg::DacCommand, msg::AdcFrame, msg::Reference, msg::Measurement,
                             msg::VoltageCommand, msg::ControllerStatus, msg::AmplifierStatus,
                             msg::LoadEvent, msg::SimTruth, msg::ClockTick, msg::CycleDone,
                             msg::Heartbeat, msg::EStop, msg::RunConfig>(pp, o)),
        ws(pp) {
    if (o.observation ||
        std::find(o.topics.begin(), o.topics.end(), kObservationTopic) != o.topics.end())
      readers.push_back(
          std::make_unique<TypedReader<msg::Observation>>(pp, kObservationTopic, std::string()));
    for (const auto& r : readers) ws.attach(r->condition());
  }
  DomainParticipant pp;
  std::vector<std::unique_ptr<AnyReader>> readers;
  WaitSet ws;
};

Tap::Tap(const TapOptions& options) {
  for (std::size_t t : options.topics) {
    if (t > kObservationTopic) throw std::out_of_range("Tap: topic index " + std::to_string(t));
  }
  impl_ = std::make_unique<Impl>(options);
}

Tap::~Tap() = default;

std::size_t Tap::poll(const std::function<void(const TapSample&)>& fn) {
  std::size_t n = 0;
  for (const auto& r : impl_->readers) n += r->poll(fn);
  return n;
}

bool Tap::wait(std::chrono::milliseconds timeout) { return !impl_->ws.wait(timeout).empty(); }

std::size_t Tap::matched_writers(std::size_t topic) const {
  std::size_t n = 0;
  for (const auto& r : impl_->readers) {
    if (r->index == topic) n += r->matched();
  }
  return n;
}

DomainParticipant& Tap::participant() { return impl_->pp; }

}  // namespace hasel::observe
