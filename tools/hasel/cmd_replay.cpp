// hasel replay RECORDING: republishes the recorded topics on a domain, so a dashboard, an
// echo/hz, an outside tool or a controller can be run against a recorded experiment.
//
// Timing (--mode): `original` keeps the recorder's arrival times (rx_time_ns, scaled by
// --speed), `fast` writes as fast as it can, `stepped` writes one sample time at a time (every
// sample of that time, then --step-ms of pause). Samples keep their fields (seq, sample_time_ns,
// ...) as recorded; device/simulation topics go to the partition they were recorded in (or
// --partition).
//
// Safety: the rig drives a 10 kV amplifier. Command topics (hasel/dev/dac_command,
// hasel/eng/voltage_command) are replayed only with --with-commands, never into the "rig"
// (hardware) partition, and not while a process named amplifier_output is on the domain.
// Lockstep and configuration topics (ClockTick, CycleDone, Heartbeat, EStop, RunConfig) are
// not replayed unless named in --topic.
#include <chrono>
#include <cstdio>
#include <map>
#include <memory>
#include <set>
#include <stdexcept>
#include <string>
#include <thread>
#include <tuple>
#include <type_traits>
#include <vector>

#include "commands.hpp"
#include "hasel/dds/dds.hpp"
#include "hasel/deploy/process.hpp"
#include "hasel/observe/discovery.hpp"
#include "hasel/observe/recording_rows.hpp"
#include "hasel/observe/sample_json.hpp"
#include "hasel/observe/tap.hpp"

namespace hasel::cli {
namespace {

using Clock = std::chrono::steady_clock;
using namespace hasel::dds;

struct ReplayArgs {
  std::string recording;
  int domain = 42;
  std::string tag;
  std::string partition;  // "" = as recorded
  std::vector<std::string> topics;
  std::string mode = "original";
  double speed = 1.0;
  double step_ms = 1.0;
  bool with_commands = false;
  double settle_s = 1.0;
};

struct AnyWriter {
  virtual ~AnyWriter() = default;
  virtual void write(const void* sample) = 0;
  virtual uint32_t matched() const = 0;
};

template <typename T>
struct TypedWriter final : AnyWriter {
  TypedWriter(const DomainParticipant& p, const std::string& partition)
      : topic(p), writer(p, topic, qos(partition)) {}
  static Qos qos(const std::string& partition) {
    Qos q = qos_for(TopicTraits<T>::profile);
    if (!partition.empty()) q.partition(partition);
    return q;
  }
  void write(const void* sample) override { writer.write(*static_cast<const T*>(sample)); }
  uint32_t matched() const override { return writer.matched_readers(); }
  Topic<T> topic;
  DataWriter<T> writer;
};

template <typename... Ts>
std::unique_ptr<AnyWriter> make_writer(std::size_t index, const DomainParticipant& p,
                                       const std::string& partition) {
  static_assert(sizeof...(Ts) == std::size(kAllTopics), "add the new topic type to replay");
  std::unique_ptr<AnyWriter> out;
  std::size_t i = 0;
  const auto add = [&](auto tag) {
    using T = typename decltype(tag)::type;
    if (i++ == index) out = std::make_unique<TypedWriter<T>>(p, partition);
  };
  (add(std::common_type<Ts>{}), ...);
  return out;
}

bool is_command(std::size_t t) {
  const auto n = kAllTopics[t].name;
  return n == topic_names::kDacCommand || n == topic_names::kVoltageCommand;
}

void run_replay(const ReplayArgs& a) {
  if (a.mode != "original" && a.mode != "fast" && a.mode != "stepped")
    throw std::invalid_argument("--mode " + a.mode + ": expected original, fast or stepped");
  if (!(a.speed > 0)) throw std::invalid_argument("--speed must be > 0");
  std::vector<std::size_t> topics;
  if (a.topics.empty()) {
    for (std::size_t t = 0; t < std::size(kAllTopics); ++t) {
      if (kAllTopics[t].per_actuator && (a.with_commands || !is_command(t))) topics.push_back(t);
    }
  } else {
    for (const auto& name : a.topics) {
      const std::size_t t = observe::require_topic(name);
      if (t == observe::kObservationTopic)
        throw std::invalid_argument("--topic " + name +
                                    ": the Observation topic is not recorded (the recorder "
                                    "publishes it from the recorded topics)");
      if (is_command(t) && !a.with_commands)
        throw std::invalid_argument("--topic " + name +
                                    ": a command topic; replaying it needs --with-commands");
      topics.push_back(t);
    }
  }
  const auto samples = observe::read_recorded_samples(a.recording, topics);
  if (samples.empty()) throw std::runtime_error(a.recording + ": no samples of the chosen topics");

  observe::TapOptions o;
  o.domain = a.domain;
  o.tag = a.tag;
  if (a.with_commands) {
    const observe::DomainView v = observe::discover(o, std::chrono::milliseconds(1000));
    for (const auto& p : v.participants) {
      if (p.process.find("amplifier_output") != std::string::npos)
        throw std::runtime_error("--with-commands: amplifier_output (pid " + std::to_string(p.pid) +
                                 ") is on domain " + std::to_string(a.domain) +
                                 "; command topics are not replayed to an amplifier");
    }
  }
  DomainParticipant pp = observe::make_observer_participant(o);
  std::map<std::pair<std::size_t, std::string>, std::unique_ptr<AnyWriter>> writers;
  std::map<std::size_t, std::size_t> per_topic;
  for (const auto& s : samples) {
    const bool partitioned = partitioned_by_deployment(kAllTopics[s.topic].layer);
    const std::string part = partitioned ? (a.partition.empty() ? s.partition : a.partition) : "";
    if (is_command(s.topic) && part == partitions::kRig)
      throw std::runtime_error("command topic " + std::string(kAllTopics[s.topic].name) +
                               " would be replayed into the hardware partition \"rig\": refused");
    auto& w = writers[{s.topic, part}];
    if (!w) {
      w = make_writer<msg::DacCommand, msg::AdcFrame, msg::Reference, msg::Measurement,
                      msg::VoltageCommand, msg::ControllerStatus, msg::AmplifierStatus,
                      msg::LoadEvent, msg::SimTruth, msg::ClockTick, msg::CycleDone, msg::Heartbeat,
                      msg::EStop, msg::RunConfig>(s.topic, pp, part);
    }
    ++per_topic[s.topic];
  }
  std::printf("replay: %s: %zu samples of %zu topics, mode %s", a.recording.c_str(), samples.size(),
              per_topic.size(), a.mode.c_str());
  if (a.mode == "original") std::printf(" x%.3g", a.speed);
  std::printf(", domain %d%s\n", a.domain, a.tag.empty() ? "" : (" tag " + a.tag).c_str());
  std::fflush(stdout);
  std::this_thread::sleep_for(std::chrono::duration<double>(a.settle_s));  // discovery

  const deploy::StopSignals signals;
  const auto start = Clock::now();
  const int64_t rx0 = samples.front().rx_time_ns;
  std::size_t written = 0;
  int64_t group_time = samples.front().sample_time_ns;
  for (const auto& s : samples) {
    if (signals.received()) break;
    const bool partitioned = partitioned_by_deployment(kAllTopics[s.topic].layer);
    const std::string part = partitioned ? (a.partition.empty() ? s.partition : a.partition) : "";
    if (a.mode == "original") {
      const auto due =
          start + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(
                      static_cast<double>(s.rx_time_ns - rx0) * 1e-9 / a.speed));
      std::this_thread::sleep_until(due);
    } else if (a.mode == "stepped" && s.sample_time_ns != group_time) {
      group_time = s.sample_time_ns;
      std::this_thread::sleep_for(std::chrono::duration<double, std::milli>(a.step_ms));
    }
    writers[{s.topic, part}]->write(s.bytes.data());
    ++written;
  }
  const double wall = std::chrono::duration<double>(Clock::now() - start).count();
  const double span = static_cast<double>(samples.back().rx_time_ns - rx0) * 1e-9;
  std::printf("replay: wrote %zu samples in %.2f s (recorded span %.2f s)\n", written, wall, span);
  for (const auto& [t, n] : per_topic)
    std::printf("replay:   %-30s %zu\n", std::string(kAllTopics[t].name).c_str(), n);
  std::this_thread::sleep_for(std::chrono::milliseconds(200));  // let the last samples go out
  if (signals.received())
    throw std::runtime_error("interrupted after " + std::to_string(written) + " samples");
}

}  // namespace

void register_replay(CLI::App& app) {
  auto a = std::make_shared<ReplayArgs>();
  auto* sub = app.add_subcommand("replay",
                                 "republish a recording's topics on a DDS domain "
                                 "(original timing, as fast as possible, or stepped)");
  sub->add_option("recording", a->recording, "recording (.db)")
      ->required()
      ->check(CLI::ExistingFile);
  sub->add_option("--domain", a->domain, "DDS domain id")
      ->capture_default_str()
      ->check(CLI::Range(0, 232));
  sub->add_option("--tag", a->tag, "discovery tag");
  sub->add_option("--partition", a->partition,
                  "partition for device/simulation topics (default: as recorded)");
  sub->add_option("--topic", a->topics,
                  "topic to replay (repeatable; default: every per-actuator "
                  "topic except the commands)");
  sub->add_option("--mode", a->mode, "original | fast | stepped")->capture_default_str();
  sub->add_option("--speed", a->speed, "time scale of --mode original (2 = twice as fast)")
      ->capture_default_str();
  sub->add_option("--step-ms", a->step_ms, "pause between sample times in --mode stepped [ms]")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  sub->add_flag(
      "--with-commands", a->with_commands,
      "also replay DacCommand/VoltageCommand (refused with an amplifier_output on the domain)");
  sub->add_option("--settle", a->settle_s, "discovery time before the first sample [s]")
      ->capture_default_str()
      ->check(CLI::Range(0.0, 60.0));
  sub->callback([a] { run_replay(*a); });
}

}  // namespace hasel::cli
