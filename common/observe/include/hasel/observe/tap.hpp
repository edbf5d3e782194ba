// The read-only DDS tap: one reader per chosen rig topic on a domain, no writer at all, so
// joining a running rig (lockstep or real time) adds readers and nothing else. Used by
// `hasel dashboard`, `echo`, `hz` and the Foxglove bridge.
//
// Reader QoS: dds::observer_reader_qos (common/dds qos_profiles.hpp), never one that can slow
// a writer down.
//   control_stream, lockstep, event  best-effort, keep-all, volatile: matches any writer; a
//                                    reliable keep-all writer (ClockTick, LoadEvent) never
//                                    waits for this reader's acknowledgements
//   status, estop, config            the writer's reliability and transient-local durability
//                                    (so the latched state reaches a late joiner), keep-all;
//                                    those writers keep the last 1/16/32 samples, so a slow
//                                    reader only misses overwritten ones
// Device and simulation topics are read in each of `partitions` (the deployment's: "sim" for
// the simulated rig, "rig" on hardware); the others in the default partition. With
// `observation`, also the derived Observation topic (observation.hpp; status profile), whose
// samples come with TapSample::topic == kObservationTopic.
//
// On a secured domain (DDS Security, docs/safety.md) the tools join with the identity
// `observer` of `hasel security init` (observer_security()): it may read every topic and
// write none, so Cyclone refuses any writer such a participant would create.
#pragma once

#include <chrono>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "hasel/dds/domain_participant.hpp"
#include "hasel/dds/qos.hpp"
#include "hasel/dds/qos_profiles.hpp"
#include "hasel/observe/observation.hpp"

namespace hasel::observe {

struct TapOptions {
  int domain = 42;
  std::string tag;  // discovery tag of the rig ([A-Za-z0-9_.-]; "" = none)
  std::vector<std::string> partitions = {"sim"};
  // Indices into dds::kAllTopics, or kObservationTopic; empty = every rig topic.
  std::vector<std::size_t> topics;
  bool observation = false;  // also read hasel/observe/actuator (kObservationTopic)
  // Set: DDS Security with these files (see observer_security()).
  std::optional<dds::SecurityFiles> security;
  // Appended to the Cyclone configuration (a <CycloneDDS> fragment), e.g. a DDS Security
  // section once the rig uses it. With CYCLONEDDS_URI set, the configuration starts from
  // there (as the services do); unset, it is loopback only (dds::loopback_config_xml).
  std::string extra_config_xml;
};

// The participant the tap (and the other read-only tools) join with.
dds::DomainParticipant make_observer_participant(const TapOptions& options);

// The identity of the read-only tools (dashboard, foxglove, topics, echo, hz).
inline constexpr const char* kObserverIdentity = "observer";
// The security files of identity `observer` in `dir` (a `hasel security init` folder), else
// in $HASEL_SECURITY_DIR when `dir` is empty; nullopt when neither is set. Throws as
// dds::security_files (a missing file names it and the command that makes it).
std::optional<dds::SecurityFiles> observer_security(const std::string& dir);

struct TapSample {
  std::size_t topic;  // index in dds::kAllTopics
  const void* data;   // the hasel_<Type>
  int64_t source_timestamp_ns;
  int64_t publication_handle;  // identifies the writer
  const std::string& partition;
};

class Tap {
 public:
  explicit Tap(const TapOptions& options);
  ~Tap();
  Tap(const Tap&) = delete;
  Tap& operator=(const Tap&) = delete;

  // Takes every sample that has arrived and calls `fn` for each valid one; returns how many.
  std::size_t poll(const std::function<void(const TapSample&)>& fn);
  // Blocks until a sample is there (true) or `timeout` passes (false).
  bool wait(std::chrono::milliseconds timeout);
  // Writers matched by the reader(s) of `topic` (all partitions).
  std::size_t matched_writers(std::size_t topic) const;

  dds::DomainParticipant& participant();

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace hasel::observe
