// The QoS of a data stream in each clock mode.
#pragma once

#include <string>
#include <string_view>

#include "hasel/dds/dds.hpp"
#include "hasel/service/args.hpp"

namespace hasel::service {

/// USER_DATA of the controller's VoltageCommand writer: the amplifier accepts commands only
/// from a writer that carries it (a claim; under DDS Security the permissions prove it).
inline constexpr std::string_view kControllerWriterRole = "hasel.role=controller";

// QoS: realtime uses the topic's profile (control_stream = best-effort keep-last 1); lockstep
// makes every data stream reliable keep-all (the lockstep profile), so no sample is dropped.

template <typename T>
dds::Qos stream_qos(Mode mode, const std::string& partition) {
  if (mode == Mode::kRealtime || dds::TopicTraits<T>::profile != dds::Profile::kControlStream) {
    return dds::topic_qos<T>(partition);
  }
  dds::Qos q = dds::qos_for(dds::Profile::kLockstep);
  if (!partition.empty() && dds::partitioned_by_deployment(dds::TopicTraits<T>::layer)) {
    q.partition(partition);
  }
  return q;
}

}  // namespace hasel::service
