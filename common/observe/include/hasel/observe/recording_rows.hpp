// The samples of a recording read back as the DDS structs they were (for `hasel replay`), in
// the order the recorder received them (rx_time_ns), with that arrival time, so a replay can
// keep the original timing.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

namespace hasel::observe {

struct RecordedSample {
  std::size_t topic = 0;   // index in dds::kAllTopics
  int64_t rx_time_ns = 0;  // when the recorder received it (its CLOCK_REALTIME)
  int64_t sample_time_ns = 0;
  std::string partition;             // "" = default partition
  std::vector<unsigned char> bytes;  // the hasel_<Type>
};

// Every sample of `topics` (indices into dds::kAllTopics) recorded in `path`, ordered by
// (rx_time_ns, topic, sample_time_ns). Topics the recording does not hold are skipped. Throws
// recording::RecordingError naming the file on a missing or foreign file.
std::vector<RecordedSample> read_recorded_samples(const std::string& path,
                                                  const std::vector<std::size_t>& topics);

}  // namespace hasel::observe
