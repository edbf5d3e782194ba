// Who is on a domain: Cyclone's built-in topics DCPSParticipant, DCPSPublication and
// DCPSSubscription read by a read-only participant (`hasel topics`). Each participant with its
// process name, pid and host (the __ProcessName/__Pid/__Hostname properties Cyclone puts in
// the participant QoS), each writer and reader with topic, type, partitions and QoS.
#pragma once

#include <chrono>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "hasel/observe/tap.hpp"

namespace hasel::observe {

struct Endpoint {
  std::string guid, participant_guid;
  bool writer = false;
  std::string topic, type;
  std::vector<std::string> partitions;  // empty = the default partition
  std::string qos;                      // dds::Qos::to_string() of the endpoint's QoS
};

struct Participant {
  std::string guid;
  std::string process, host;
  long pid = 0;
  bool self = false;  // the discovering participant
  std::vector<Endpoint> endpoints;
};

struct DomainView {
  std::vector<Participant> participants;  // sorted by process, pid
  std::size_t writers() const;
  std::size_t readers() const;
  nlohmann::json to_json() const;
  std::string to_text() const;  // the table `hasel topics` prints
};

// Joins the domain, waits `settle` for discovery, and returns what it saw.
DomainView discover(const TapOptions& options, std::chrono::milliseconds settle);

}  // namespace hasel::observe
