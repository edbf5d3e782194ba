#include "recorder_dds.hpp"

#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <memory>
#include <ostream>
#include <type_traits>
#include <vector>

#include "hasel/dds/dds.hpp"
#include "hasel/recording/rig_topics.hpp"

namespace hasel::recorder {
namespace {

using namespace hasel::dds;
using Clock = std::chrono::steady_clock;

int64_t realtime_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

// Reader QoS: the observation path (observer_reader_qos in common/dds qos_profiles.hpp), so a
// stalled recorder costs recorded rows, counted as losses, never a write of the loop.
// Device and simulation topics: one reader per deployment partition, so every row knows the
// partition it came from (a rig and its shadow twin write the same topics).
Qos reader_qos(const TopicInfo& info, const std::string& partition) {
  Qos q = observer_reader_qos(info.profile);
  if (!partition.empty()) q.partition(partition);
  return q;
}

struct AnyReader {
  virtual ~AnyReader() = default;
  virtual size_t drain(RecorderNode& node) = 0;
  virtual const Entity& condition() const = 0;
};

template <typename T>
struct TypedReader final : AnyReader {
  TypedReader(const DomainParticipant& p, std::string part)
      : index(*recording::rig_topic_index(TopicTraits<T>::name)),
        partition(std::move(part)),
        topic(p),
        reader(p, topic, reader_qos(TopicTraits<T>::info(), partition)),
        ready(reader) {}
  size_t drain(RecorderNode& node) override {
    size_t n = 0;
    const auto samples = reader.take_with_info();
    const int64_t rx = realtime_ns();
    for (const Sample<T>& s : samples) {
      if (!s.info.valid_data) continue;
      node.on_sample(index, &s.data, static_cast<int64_t>(s.info.publication_handle), rx, partition);
      ++n;
    }
    return n;
  }
  const Entity& condition() const override { return ready; }

  size_t index;
  std::string partition;
  Topic<T> topic;
  DataReader<T> reader;
  ReadCondition ready;
};

template <typename... Ts>
std::vector<std::unique_ptr<AnyReader>> make_readers(const DomainParticipant& p,
                                                     const RecorderConfig& cfg) {
  std::vector<std::unique_ptr<AnyReader>> out;
  const auto add = [&](auto tag) {
    using T = typename decltype(tag)::type;
    if (partitioned_by_deployment(TopicTraits<T>::layer) && !cfg.partitions.empty()) {
      for (const std::string& part : cfg.partitions) out.push_back(std::make_unique<TypedReader<T>>(p, part));
    } else {
      out.push_back(std::make_unique<TypedReader<T>>(p, std::string()));
    }
  };
  (add(std::common_type<Ts>{}), ...);
  return out;
}

// As the services (common/service make_pp): with CYCLONEDDS_URI set (the launcher, compose,
// a deployment across hosts) Cyclone's configuration comes from there, e.g. another interface
// and unicast peers, and --tag is added as a Discovery/Tag fragment; unset, loopback only.
DomainParticipant make_participant(const RecorderConfig& cfg) {
  const auto domain = static_cast<dds_domainid_t>(cfg.domain);
  if (const char* uri = std::getenv("CYCLONEDDS_URI"); uri != nullptr && *uri != '\0') {
    std::string config = uri;
    if (!cfg.tag.empty()) {
      config += ",<CycloneDDS><Domain Id=\"any\"><Discovery><Tag>" + cfg.tag +
                "</Tag></Discovery></Domain></CycloneDDS>";
    }
    return DomainParticipant(Domain::acquire(domain, config));
  }
  LoopbackOptions net;
  net.tag = cfg.tag;
  return make_loopback_participant(domain, net);
}

}  // namespace

int run_recorder(const RecorderConfig& cfg, const std::atomic<bool>& stop, std::ostream& out) {
  const auto start = Clock::now();
  RecorderNode node(cfg, start);  // creates the file first: a bad path fails before DDS

  auto pp = make_participant(cfg);
  auto readers = make_readers<msg::DacCommand, msg::AdcFrame, msg::Reference, msg::Measurement,
                              msg::VoltageCommand, msg::ControllerStatus, msg::AmplifierStatus,
                              msg::LoadEvent, msg::SimTruth, msg::ClockTick, msg::CycleDone,
                              msg::Heartbeat, msg::EStop, msg::RunConfig>(pp, cfg);
  static_assert(std::size(kAllTopics) == 14, "add the new topic type to make_readers<>");

  Topic<msg::Heartbeat> hb_topic(pp);
  DataWriter<msg::Heartbeat> hb_writer(pp, hb_topic, topic_qos<msg::Heartbeat>());
  msg::Heartbeat hb{};
  set_string(hb.service, cfg.service_name);
  hb.pid = static_cast<int32_t>(getpid());
  auto beat = [&](hasel_ServiceState state) {
    hb.state = state;
    hb.sample_time_ns = hb.source_time_ns = realtime_ns();
    hb.uptime_ns = std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now() - start).count();
    hb_writer.write(hb);
    ++hb.seq;
  };

  WaitSet ws(pp);
  for (const auto& r : readers) ws.attach(r->condition());
  out << "recorder: recording " << std::size(kAllTopics)
      << " topics on domain " << cfg.domain << (cfg.tag.empty() ? "" : " tag " + cfg.tag)
      << " (partitions";
  for (const auto& p : cfg.partitions) out << " " << p;
  out << ") into " << cfg.output << std::endl;

  beat(hasel_SERVICE_RUNNING);
  auto next_beat = Clock::now() + std::chrono::milliseconds(cfg.heartbeat_ms);
  const auto wait = std::chrono::milliseconds(std::min(cfg.batch_ms, 20));
  const bool timed = cfg.duration_s > 0;
  const auto end = start + std::chrono::duration_cast<Clock::duration>(
                               std::chrono::duration<double>(cfg.duration_s));
  while (!stop.load() && !(timed && Clock::now() >= end)) {
    ws.wait(wait);
    for (const auto& r : readers) r->drain(node);
    const auto now = Clock::now();
    node.maybe_flush(now);
    if (auto s = node.maybe_status(now)) out << *s << std::endl;
    if (now >= next_beat) {
      beat(hasel_SERVICE_RUNNING);
      next_beat = now + std::chrono::milliseconds(cfg.heartbeat_ms);
    }
  }
  beat(hasel_SERVICE_STOPPING);
  for (const auto& r : readers) r->drain(node);  // what arrived meanwhile
  node.close();
  out << node.status_line() << "\n" << node.final_report() << std::flush;
  return 0;
}

}  // namespace hasel::recorder
