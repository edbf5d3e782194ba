// RunConfigPublisher: a service's effective configuration on hasel/sys/run_config (RunConfig),
// written once when the service starts. The `config` QoS profile is reliable and
// transient-local, so a recorder that joins later still receives it and stores it beside the
// data (the recording's run_configs table, origin "dds"). run_id is the run's discovery tag
// ("" when the service runs without one); service is the Heartbeat instance name.
#pragma once

#include <cstddef>
#include <nlohmann/json.hpp>
#include <string>

#include "hasel/dds/dds.hpp"

namespace hasel::service {

/// The JSON stored in RunConfig.config_json: `config` dumped when it fits in `limit` bytes;
/// else a small object that says so ({"error": ..., "bytes": N}), never a cut-off text.
std::string run_config_json(const nlohmann::json& config, std::size_t limit);

class RunConfigPublisher {
 public:
  RunConfigPublisher(const dds::DomainParticipant& pp, const std::string& instance,
                     const std::string& run_id, const nlohmann::json& config);

 private:
  dds::Topic<msg::RunConfig> topic_;
  dds::DataWriter<msg::RunConfig> writer_;
};

}  // namespace hasel::service
