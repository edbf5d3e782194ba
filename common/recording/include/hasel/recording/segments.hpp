// A run recorded in segments: a recorder restarted after it died (kill -9, crash) continues the
// run in the next segment file beside the first, never in a file it did not write itself.
//   <dir>/<stem><ext>          segment 1 (the recorder's -o)
//   <dir>/<stem>.seg<k><ext>   segment k >= 2; its meta names the one before it:
//                              segment = k, previous_segment = <file name of segment k-1>
// `hasel export` of segment 1 reads the whole chain, one experiment, and reports the gap
// between consecutive segments (the sample times either side, the rows missing).
#pragma once

#include <string>
#include <vector>

namespace hasel::recording {

/// "<dir>/<stem>.seg<k><ext>" for k >= 2; `first` itself for k = 1.
std::string segment_path(const std::string& first, int k);

/// The segments of the run that `first` begins, in order: `first`, then each segment k whose
/// file exists and whose meta names segment k-1 as its previous (the chain ends at the first
/// that does not).
std::vector<std::string> segments_of(const std::string& first);

/// Where a restarted recorder continues the run of `first`: the next segment's path and the
/// file name of the one before it. Throws RecordingError naming the file when the last
/// segment was closed cleanly (the run's recording is complete: nothing to continue).
struct NextSegment {
  std::string path;
  int index = 1;
  std::string previous;  ///< file name of segment index-1 ("" for segment 1)
};
NextSegment next_segment(const std::string& first);

}  // namespace hasel::recording
