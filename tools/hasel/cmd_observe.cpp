// hasel topics / echo / hz: introspection of a running rig from a read-only participant
// (observe::Tap, observe::discover). Nothing here writes to the domain; on a secured domain
// (--security DIR or HASEL_SECURITY_DIR) they join as identity observer, which may not.
//
//   hasel topics [--json]                participants (process, pid, host), their writers and
//                                        readers with topic, type, partitions and QoS (Cyclone's
//                                        built-in DCPSParticipant/Publication/Subscription)
//   hasel echo TOPIC [--actuator N]      one JSON line per sample (fields of the IDL type)
//   hasel hz TOPIC                       samples per second (wall clock) per window, and per
//                                        second of sample time (lockstep: per simulated second)
// TOPIC is any rig topic or the recorder's Observation topic (hasel/observe/actuator).
#include <algorithm>
#include <chrono>
#include <cstddef>
#include <cstdio>
#include <cstring>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "commands.hpp"
#include "hasel/dds/topics.hpp"
#include "hasel/deploy/process.hpp"
#include "hasel/observe/discovery.hpp"
#include "hasel/observe/sample_json.hpp"
#include "hasel/observe/tap.hpp"

namespace hasel::cli {
namespace {

using Clock = std::chrono::steady_clock;

struct DomainArgs {
  int domain = 42;
  std::string tag;
  std::vector<std::string> partitions = {"sim"};
  std::string security_dir;
};

void add_domain_options(CLI::App* sub, DomainArgs& d) {
  sub->add_option("--domain", d.domain, "DDS domain id")
      ->capture_default_str()
      ->check(CLI::Range(0, 232));
  sub->add_option("--tag", d.tag, "discovery tag of the rig (hasel rig prints it)");
  sub->add_option("--partition", d.partitions,
                  "deployment partition(s) of device/simulation topics (sim, rig, shadow)")
      ->capture_default_str();
  add_security_option(sub, d.security_dir);
}

observe::TapOptions tap_options(const DomainArgs& d, std::vector<std::size_t> topics) {
  observe::TapOptions o;
  o.domain = d.domain;
  o.tag = d.tag;
  o.partitions = d.partitions;
  o.topics = std::move(topics);
  o.security = observe::observer_security(d.security_dir);
  return o;
}

// Every per-actuator type, the Observation included, starts with seq, sample_time_ns,
// source_time_ns, actuator_id.
static_assert(offsetof(msg::Observation, actuator_id) == offsetof(msg::Measurement, actuator_id));
static_assert(offsetof(msg::Observation, sample_time_ns) == 8 &&
              offsetof(msg::Measurement, sample_time_ns) == 8);

uint32_t actuator_of(const void* sample) {
  uint32_t a;
  std::memcpy(&a, static_cast<const char*>(sample) + offsetof(msg::Measurement, actuator_id),
              sizeof a);
  return a;
}

struct TopicsArgs {
  DomainArgs d;
  double wait_s = 2.0;
  bool json = false;
};

struct EchoArgs {
  DomainArgs d;
  std::string topic;
  std::optional<uint32_t> actuator;
  long count = 0;
  double duration_s = 0;
};

struct HzArgs {
  DomainArgs d;
  std::string topic;
  std::optional<uint32_t> actuator;
  double window_s = 1.0;
  double duration_s = 0;
};

// Runs `poll_once` until a stop signal, `duration_s` (> 0) or poll_once returning false.
template <typename Fn>
void loop_until_stopped(double duration_s, Fn poll_once) {
  const deploy::StopSignals signals;
  const auto end = Clock::now() + std::chrono::duration_cast<Clock::duration>(
                                      std::chrono::duration<double>(duration_s));
  while (!signals.received() && !(duration_s > 0 && Clock::now() >= end)) {
    if (!poll_once()) break;
  }
}

void run_echo(const EchoArgs& a) {
  const std::size_t t = observe::require_topic(a.topic);
  if (a.actuator && !observe::topic_per_actuator(t))
    throw std::invalid_argument("--actuator: topic " + std::string(observe::topic_name(t)) +
                                " is not per actuator");
  observe::Tap tap(tap_options(a.d, {t}));
  long n = 0;
  loop_until_stopped(a.duration_s, [&] {
    tap.wait(std::chrono::milliseconds(50));
    tap.poll([&](const observe::TapSample& s) {
      if (a.count > 0 && n >= a.count) return;
      if (a.actuator && actuator_of(s.data) != *a.actuator) return;
      nlohmann::json j = observe::sample_json(s.topic, s.data);
      if (!s.partition.empty()) j["partition"] = s.partition;
      std::printf("%s\n", j.dump().c_str());
      ++n;
    });
    std::fflush(stdout);
    return !(a.count > 0 && n >= a.count);
  });
}

void run_hz(const HzArgs& a) {
  const std::size_t t = observe::require_topic(a.topic);
  if (a.actuator && !observe::topic_per_actuator(t))
    throw std::invalid_argument("--actuator: topic " + std::string(observe::topic_name(t)) +
                                " is not per actuator");
  observe::Tap tap(tap_options(a.d, {t}));
  std::printf("hz: %s on domain %d%s, window %.2f s\n", std::string(observe::topic_name(t)).c_str(),
              a.d.domain, a.d.tag.empty() ? "" : (" tag " + a.d.tag).c_str(), a.window_s);
  std::fflush(stdout);
  long n = 0, total = 0;
  int64_t t_min = 0, t_max = 0;
  auto start = Clock::now();
  loop_until_stopped(a.duration_s, [&] {
    tap.wait(std::chrono::milliseconds(20));
    tap.poll([&](const observe::TapSample& s) {
      if (a.actuator && actuator_of(s.data) != *a.actuator) return;
      int64_t st;
      std::memcpy(&st, static_cast<const char*>(s.data) + 8, sizeof st);  // after seq
      if (n == 0) t_min = t_max = st;
      t_min = std::min(t_min, st);
      t_max = std::max(t_max, st);
      ++n;
      ++total;
    });
    const double dt = std::chrono::duration<double>(Clock::now() - start).count();
    if (dt >= a.window_s) {
      const double span = static_cast<double>(t_max - t_min) * 1e-9;
      std::printf("hz: %8.1f /s wall  (%ld samples in %.2f s)", static_cast<double>(n) / dt, n, dt);
      if (n > 1 && span > 0)
        std::printf("  %8.1f /s of sample time  (sample_time_ns %lld .. %lld)",
                    static_cast<double>(n - 1) / span, static_cast<long long>(t_min),
                    static_cast<long long>(t_max));
      std::printf("\n");
      std::fflush(stdout);
      n = 0;
      start = Clock::now();
    }
    return true;
  });
  std::printf("hz: %ld samples in all\n", total);
}

void run_topics(const TopicsArgs& a) {
  const observe::DomainView v = observe::discover(
      tap_options(a.d, {}), std::chrono::milliseconds(static_cast<long>(a.wait_s * 1000)));
  if (a.json) {
    std::printf("%s\n", v.to_json().dump(2).c_str());
  } else {
    std::printf("domain %d%s\n%s", a.d.domain, a.d.tag.empty() ? "" : (" tag " + a.d.tag).c_str(),
                v.to_text().c_str());
  }
}

}  // namespace

void register_observe(CLI::App& app) {
  {
    auto a = std::make_shared<TopicsArgs>();
    auto* sub = app.add_subcommand("topics",
                                   "list participants, writers and readers (topic, type, "
                                   "partitions, QoS) on a DDS domain");
    add_domain_options(sub, a->d);
    sub->add_option("--wait", a->wait_s, "discovery time before listing [s]")
        ->capture_default_str()
        ->check(CLI::Range(0.0, 60.0));
    sub->add_flag("--json", a->json, "print JSON instead of the table");
    sub->callback([a] { run_topics(*a); });
  }
  {
    auto a = std::make_shared<EchoArgs>();
    auto* sub = app.add_subcommand("echo", "print the samples of a topic as JSON lines");
    sub->add_option("topic", a->topic,
                    "topic: hasel/eng/measurement, eng/measurement, measurement, "
                    "or the type name (also hasel/observe/actuator, Observation)")
        ->required();
    add_domain_options(sub, a->d);
    sub->add_option("--actuator", a->actuator, "only this actuator_id");
    sub->add_option("--count,-n", a->count, "stop after N samples (0 = no limit)")
        ->check(CLI::NonNegativeNumber);
    sub->add_option("--duration", a->duration_s, "stop after S seconds (0 = until Ctrl-C)")
        ->check(CLI::NonNegativeNumber);
    sub->callback([a] { run_echo(*a); });
  }
  {
    auto a = std::make_shared<HzArgs>();
    auto* sub = app.add_subcommand("hz", "print the sample rate of a topic");
    sub->add_option("topic", a->topic, "topic (as for echo)")->required();
    add_domain_options(sub, a->d);
    sub->add_option("--actuator", a->actuator, "only this actuator_id");
    sub->add_option("--window", a->window_s, "averaging window [s]")
        ->capture_default_str()
        ->check(CLI::Range(0.05, 3600.0));
    sub->add_option("--duration", a->duration_s, "stop after S seconds (0 = until Ctrl-C)")
        ->check(CLI::NonNegativeNumber);
    sub->callback([a] { run_hz(*a); });
  }
}

}  // namespace hasel::cli
