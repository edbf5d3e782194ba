#include "hasel/recording/segments.hpp"

#include <filesystem>

#include "hasel/recording/reader.hpp"

namespace hasel::recording {

namespace fs = std::filesystem;

std::string segment_path(const std::string& first, int k) {
  if (k <= 1) return first;
  const fs::path p(first);
  return (p.parent_path() /
          (p.stem().string() + ".seg" + std::to_string(k) + p.extension().string()))
      .string();
}

std::vector<std::string> segments_of(const std::string& first) {
  std::vector<std::string> out{first};
  for (int k = 2;; ++k) {
    const std::string p = segment_path(first, k);
    std::error_code ec;
    if (!fs::exists(p, ec)) break;
    const auto meta = RecordingReader(p).meta();
    const auto prev = meta.find("previous_segment");
    if (prev == meta.end() || prev->second != fs::path(out.back()).filename().string()) break;
    out.push_back(p);
  }
  return out;
}

NextSegment next_segment(const std::string& first) {
  std::error_code ec;
  if (!fs::exists(first, ec)) return {first, 1, ""};
  const auto segs = segments_of(first);
  const std::string& last = segs.back();
  const auto meta = RecordingReader(last).meta();
  const auto clean = meta.find("clean_shutdown");
  if (clean != meta.end() && clean->second == "1")
    throw RecordingError(last +
                         ": closed cleanly: the run's recording is complete, there is nothing to "
                         "continue (choose another name, or allow overwriting)");
  const int k = static_cast<int>(segs.size()) + 1;
  const std::string p = segment_path(first, k);
  if (fs::exists(p, ec))
    throw RecordingError(p + ": exists but does not continue " +
                         fs::path(last).filename().string() +
                         " (its meta previous_segment differs): remove it or record elsewhere");
  return {p, k, fs::path(last).filename().string()};
}

}  // namespace hasel::recording
