// MCAP (https://mcap.dev/spec) export of a recording, for Foxglove Studio, PlotJuggler and
// the mcap tools. One channel per recorded (topic, partition), message encoding "json" (the
// sample as sample_json writes it), schema encoding "jsonschema" from the IDL fields
// (json_schema); log_time = when the recorder received the sample (rx_time_ns), publish_time
// = the sample's sample_time_ns (simulation time in lockstep, CLOCK_REALTIME in real time).
// Messages are written in chunks compressed with zstd or lz4 (LZ4 frame), or uncompressed.
// The file has Header, Schema and Channel records, Chunks, DataEnd and Footer (no summary
// section: readers that need one, such as an indexed reader, rebuild it by scanning).
#pragma once

#include <cstddef>
#include <cstdint>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "hasel/recording/schema.hpp"

namespace hasel::observe {

enum class McapCompression { kNone, kZstd, kLz4 };
McapCompression mcap_compression_from_name(const std::string& name);  // "zstd", "lz4", "none"

// JSON Schema (draft 2020-12 subset) of a topic's samples: one property per IDL field.
nlohmann::json json_schema(const recording::TopicSchema& schema);

class McapWriter {
 public:
  McapWriter(const std::string& path, McapCompression compression,
             std::size_t chunk_bytes = 1 << 20);
  ~McapWriter();
  McapWriter(const McapWriter&) = delete;
  McapWriter& operator=(const McapWriter&) = delete;

  uint16_t add_schema(const std::string& name, const std::string& encoding,
                      const std::string& data);
  uint16_t add_channel(uint16_t schema_id, const std::string& topic, const std::string& encoding,
                       const std::map<std::string, std::string>& metadata);
  void write_message(uint16_t channel, uint32_t sequence, uint64_t log_time_ns,
                     uint64_t publish_time_ns, const std::string& data);
  void close();  // flushes the open chunk, writes DataEnd, Footer, magic

  std::size_t messages() const { return messages_; }
  std::size_t chunks() const { return chunks_; }

 private:
  void flush_chunk();
  void put_record(std::string& to, uint8_t opcode, const std::string& body);

  std::string path_;
  std::ofstream out_;
  McapCompression compression_;
  std::size_t chunk_bytes_;
  std::string chunk_;  // uncompressed records of the open chunk
  uint64_t chunk_start_ = 0, chunk_end_ = 0;
  uint16_t next_schema_ = 1, next_channel_ = 0;
  std::size_t messages_ = 0, chunks_ = 0;
  bool closed_ = false;
};

struct McapExportResult {
  std::size_t messages = 0, channels = 0, chunks = 0;
};

// Every topic of the recording (or only `topics`, indices into dds::kAllTopics) into `out`.
McapExportResult export_mcap(const std::string& recording, const std::string& out,
                             McapCompression compression, std::vector<std::size_t> topics = {});

}  // namespace hasel::observe
