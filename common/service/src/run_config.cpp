#include "hasel/service/run_config.hpp"

#include <iostream>

#include "hasel/service/clock.hpp"
#include "hasel/service/log_line.hpp"

namespace hasel::service {

std::string run_config_json(const nlohmann::json& config, std::size_t limit) {
  std::string text = config.dump();
  if (text.size() <= limit) return text;
  return nlohmann::json{{"error", "configuration of " + std::to_string(text.size()) +
                                      " bytes exceeds RunConfig.config_json's " +
                                      std::to_string(limit) + "; see the run's files"},
                        {"bytes", text.size()}}
      .dump();
}

RunConfigPublisher::RunConfigPublisher(const dds::DomainParticipant& pp,
                                       const std::string& instance, const std::string& run_id,
                                       const nlohmann::json& config)
    : topic_(pp), writer_(pp, topic_) {
  msg::RunConfig rc{};
  rc.seq = 0;
  rc.sample_time_ns = rc.source_time_ns = realtime_ns();
  dds::set_string_truncated(rc.run_id, run_id);
  dds::set_string_truncated(rc.service, instance);
  const std::string text = run_config_json(config, hasel_CONFIG_JSON_LEN);
  if (text.size() != config.dump().size()) {
    service::LogLine() << instance << ": run config: " << text
                       << " (RunConfig carries this note instead)";
  }
  dds::set_string(rc.config_json, text);
  writer_.write(rc);
}

}  // namespace hasel::service
