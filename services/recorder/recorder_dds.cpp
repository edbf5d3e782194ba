#include "recorder_dds.hpp"

#include <unistd.h>

#include <chrono>
#include <memory>
#include <ostream>

#include "hasel/dds/dds.hpp"
#include "hasel/dds/security.hpp"
#include "hasel/observe/tap.hpp"
#include "observation_publisher.hpp"

namespace hasel::recorder {
namespace {

using namespace hasel::dds;
using Clock = std::chrono::steady_clock;

int64_t realtime_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

// The recorder reads through the observe tap (common/observe tap.hpp): every rig topic, the
// observation-path reader QoS (a stalled recorder costs recorded rows, counted as losses, never
// a write of the loop), one reader per deployment partition for the device and simulation
// topics (so every row knows the partition it came from: a rig and its shadow twin write the
// same topics), and the services' participant configuration (CYCLONEDDS_URI, else loopback).
observe::TapOptions tap_options(const RecorderConfig& cfg) {
  observe::TapOptions t;
  t.domain = cfg.domain;
  t.tag = cfg.tag;
  t.partitions = cfg.partitions;
  // HASEL_SECURITY_DIR set: DDS Security with identity "recorder".
  if (const auto sec = security_from_env("recorder"))
    t.extra_config_xml = security_config_xml(*sec);
  return t;  // no topic list: all of them
}

}  // namespace

int run_recorder(const RecorderConfig& cfg, const std::atomic<bool>& stop, std::ostream& out) {
  const auto start = Clock::now();
  RecorderNode node(cfg, start);  // creates the file first: a bad path fails before DDS

  observe::Tap tap(tap_options(cfg));
  DomainParticipant& pp = tap.participant();
  ObservationPublisher observation(pp, out);  // the dashboard's decimated view
  int64_t rx_ns = 0;                          // reception time of the batch being drained
  const auto drain = [&] {
    rx_ns = realtime_ns();
    tap.poll([&](const observe::TapSample& s) {
      node.on_sample(s.topic, s.data, s.publication_handle, rx_ns, s.partition);
      observation.on_sample(s.topic, s.data);
    });
    observation.publish_due(
        std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now().time_since_epoch())
            .count());
  };

  Topic<msg::Heartbeat> hb_topic(pp);
  DataWriter<msg::Heartbeat> hb_writer(pp, hb_topic, topic_qos<msg::Heartbeat>());
  msg::Heartbeat hb{};
  set_string(hb.service, cfg.service_name);
  hb.pid = static_cast<int32_t>(getpid());
  auto beat = [&](hasel_ServiceState state) {
    hb.state = state;
    hb.sample_time_ns = hb.source_time_ns = realtime_ns();
    hb.uptime_ns =
        std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now() - start).count();
    hb_writer.write(hb);
    ++hb.seq;
  };

  out << "recorder: recording " << std::size(kAllTopics) << " topics on domain " << cfg.domain
      << (cfg.tag.empty() ? "" : " tag " + cfg.tag) << " (partitions";
  for (const auto& p : cfg.partitions) out << " " << p;
  out << ") into " << node.path();
  if (node.segment() > 1)
    out << " (segment " << node.segment() << " of the run of " << cfg.output << ")";
  out << std::endl;

  beat(hasel_SERVICE_RUNNING);
  auto next_beat = Clock::now() + std::chrono::milliseconds(cfg.heartbeat_ms);
  const auto wait = std::chrono::milliseconds(std::min(cfg.batch_ms, 20));
  const bool timed = cfg.duration_s > 0;
  const auto end = start + std::chrono::duration_cast<Clock::duration>(
                               std::chrono::duration<double>(cfg.duration_s));
  while (!stop.load() && !(timed && Clock::now() >= end)) {
    tap.wait(wait);
    drain();
    const auto now = Clock::now();
    node.maybe_flush(now);
    if (auto s = node.maybe_status(now)) out << *s << std::endl;
    if (now >= next_beat) {
      beat(hasel_SERVICE_RUNNING);
      next_beat = now + std::chrono::milliseconds(cfg.heartbeat_ms);
    }
  }
  beat(hasel_SERVICE_STOPPING);
  drain();  // what arrived meanwhile
  observation.publish_due(0, true);
  node.close();
  out << node.status_line() << "\n" << node.final_report() << std::flush;
  return 0;
}

}  // namespace hasel::recorder
