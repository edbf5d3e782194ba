// Shared by the integration tests that collect a run from the bus: a keep-all reader of one rig
// stream (its topic with it), with the stream's QoS of the given clock mode and partition.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "hasel/dds/dds.hpp"
#include "hasel/service/qos.hpp"

namespace rig_test {

template <typename T>
struct StreamReader {
  void open(const hasel::dds::DomainParticipant& pp, hasel::service::Mode mode,
            const std::string& partition) {
    topic = std::make_unique<hasel::dds::Topic<T>>(pp);
    reader = std::make_unique<hasel::dds::DataReader<T>>(
        pp, *topic, hasel::service::stream_qos<T>(mode, partition).keep_all());
  }
  /// Appends every sample received since the last call.
  void take_into(std::vector<T>& out) {
    for (auto& s : reader->take()) out.push_back(s);
  }
  std::unique_ptr<hasel::dds::Topic<T>> topic;
  std::unique_ptr<hasel::dds::DataReader<T>> reader;
};

}  // namespace rig_test
