// The recorder publishes the decimated Observation topic (hasel/observe/actuator,
// common/observe observation.hpp) from the samples it records: it reads every rig topic
// anyway, so the dashboard can subscribe to ~40 Observations per second and actuator instead
// of the 1 kHz streams (docs/observe.md). Writing never holds the recording up: the status
// profile keeps the last sample per actuator and never waits for a reader.
#pragma once

#include <cstddef>
#include <cstdint>
#include <iosfwd>
#include <memory>

#include "hasel/dds/dds.hpp"
#include "hasel/observe/observation.hpp"

namespace hasel::recorder {

class ObservationPublisher {
 public:
  // Creates the writer on `pp`. On a secured domain whose permissions do not grant the
  // recorder the topic (material older than the topic), says so on `log` and publishes
  // nothing: the recording goes on.
  ObservationPublisher(dds::DomainParticipant& pp, std::ostream& log,
                       observe::ObservationConfig config = {});

  void on_sample(std::size_t topic, const void* sample);
  // Writes the Observations due at steady-clock time `now_ns` (all pending with `all`).
  void publish_due(int64_t now_ns, bool all = false);
  uint64_t published() const { return published_; }

 private:
  observe::ObservationBuilder builder_;
  dds::Topic<msg::Observation> topic_;
  std::unique_ptr<dds::DataWriter<msg::Observation>> writer_;
  uint64_t published_ = 0;
};

}  // namespace hasel::recorder
