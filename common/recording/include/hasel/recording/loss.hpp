// Loss accounting by sequence gaps. Every rig sample carries `seq`, counted per writer and
// instance from 0, so a gap between consecutive seq values of one stream (topic, writer,
// instance key) is a lost sample. The first sample seen of a stream only sets the baseline
// (a recorder that joins late has not lost the samples before it started).
//
// A sample can also arrive after later ones: Cyclone delivers a reliable writer's samples out
// of order while a newly matched reader catches up (seen at tick 1 of a lockstep run under
// load). A seq that fills a recorded gap is `late`, not lost and not a duplicate; so is one just
// below the first seq seen while the stream is young (its start arrived late; a seq 0 later on
// is a restart). The gaps of the last kLateWindow gap events are remembered for this; older
// ones stay lost.
//
// The head of a stream: writers count seq from 0, so a stream whose first recorded seq is N
// misses N samples before it (`head`): lost, or written before the recorder joined. A recorder
// that a deployment starts before the loop (the plant's wait_for) makes every head sample a loss.
// The tail (samples after the last recorded one) needs the writer's own count and is not known
// here.
#pragma once

#include <cstdint>
#include <map>
#include <string>
#include <tuple>
#include <vector>

namespace hasel::recording {

struct StreamStats {
  std::string topic;
  int64_t writer = 0;  // publication handle (or any writer identity)
  std::string key;     // instance key, e.g. "actuator_id=3" or "service=controller-1"
  uint64_t first_seq = 0;
  uint64_t last_seq = 0;  // highest seq seen
  uint64_t received = 0;
  uint64_t lost = 0;        // sum of gaps
  uint64_t gaps = 0;        // number of gap events
  uint64_t duplicates = 0;  // seq <= last_seq, not a restart and not late
  uint64_t restarts = 0;    // seq went back to 0: the writer started over
  uint64_t late = 0;        // arrived after a later seq (out of order), then not lost
  uint64_t head() const { return first_seq; }  // samples before the first recorded one
};

class LossCounter {
 public:
  static constexpr size_t kLateWindow = 256;  ///< gap events remembered per stream
  static constexpr uint64_t kEarlyWindow =
      64;  ///< a seq this close below the newest is a late start, not a restart
  // Records one sample; returns how many samples this one reveals as lost (0 if none).
  uint64_t observe(const std::string& topic, int64_t writer, const std::string& key, uint64_t seq);

  uint64_t total_received() const { return received_; }
  uint64_t total_lost() const { return lost_; }
  uint64_t total_head() const;               // sum of head() over the streams
  std::vector<StreamStats> streams() const;  // sorted by topic, key, writer
  // Multi-line table (one line per stream with loss, or all when all = true).
  std::string report(bool all = false) const;

 private:
  struct Stream {
    StreamStats stats;
    std::map<uint64_t, uint64_t> missing;  // not yet received: first seq -> last seq of a gap
  };
  std::map<std::tuple<std::string, std::string, int64_t>, Stream> streams_;
  uint64_t received_ = 0, lost_ = 0;
};

}  // namespace hasel::recording
