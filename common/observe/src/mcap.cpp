#include "hasel/observe/mcap.hpp"

#include <lz4frame.h>
#include <zstd.h>

#include <algorithm>
#include <stdexcept>

#include "hasel/dds/topics.hpp"
#include "hasel/observe/recording_rows.hpp"
#include "hasel/observe/sample_json.hpp"
#include "hasel/recording/rig_topics.hpp"

namespace hasel::observe {

using nlohmann::json;

namespace {

constexpr char kMagic[] = "\x89MCAP0\r\n";  // 8 bytes
constexpr uint8_t kHeader = 0x01, kFooter = 0x02, kSchema = 0x03, kChannel = 0x04, kMessage = 0x05,
                  kChunk = 0x06, kDataEnd = 0x0F;

template <typename T>
void put(std::string& s, T v) {  // little endian (x86-64, aarch64)
  s.append(reinterpret_cast<const char*>(&v), sizeof v);
}
void put_str(std::string& s, const std::string& v) {
  put<uint32_t>(s, static_cast<uint32_t>(v.size()));
  s += v;
}

std::string compress(McapCompression c, const std::string& in) {
  if (c == McapCompression::kZstd) {
    std::string out(ZSTD_compressBound(in.size()), '\0');
    const size_t n = ZSTD_compress(out.data(), out.size(), in.data(), in.size(), 3);
    if (ZSTD_isError(n)) throw std::runtime_error(std::string("zstd: ") + ZSTD_getErrorName(n));
    out.resize(n);
    return out;
  }
  if (c == McapCompression::kLz4) {
    std::string out(LZ4F_compressFrameBound(in.size(), nullptr), '\0');
    const size_t n = LZ4F_compressFrame(out.data(), out.size(), in.data(), in.size(), nullptr);
    if (LZ4F_isError(n)) throw std::runtime_error(std::string("lz4: ") + LZ4F_getErrorName(n));
    out.resize(n);
    return out;
  }
  return in;
}

const char* compression_name(McapCompression c) {
  switch (c) {
    case McapCompression::kZstd:
      return "zstd";
    case McapCompression::kLz4:
      return "lz4";
    default:
      return "";
  }
}

}  // namespace

McapCompression mcap_compression_from_name(const std::string& name) {
  if (name == "zstd") return McapCompression::kZstd;
  if (name == "lz4") return McapCompression::kLz4;
  if (name == "none") return McapCompression::kNone;
  throw std::invalid_argument("MCAP compression '" + name + "': expected zstd, lz4 or none");
}

json json_schema(const recording::TopicSchema& t) {
  json props = json::object();
  for (const auto& f : t.fields) {
    json p;
    switch (f.type) {
      case recording::FieldType::kReal:
        p["type"] = "number";
        break;
      case recording::FieldType::kInt:
      case recording::FieldType::kUInt:
        p["type"] = "integer";
        break;
      case recording::FieldType::kBool:
        p["type"] = "boolean";
        break;
      case recording::FieldType::kText:
        p["type"] = "string";
        break;
      case recording::FieldType::kEnum:
        p["type"] = "string";
        p["enum"] = f.enum_labels;
        break;
    }
    std::string d = f.c_type;
    if (!f.unit.empty()) d += ", unit " + f.unit;
    if (f.key) d += ", key";
    p["description"] = d;
    props[f.name] = p;
  }
  return {{"$schema", "https://json-schema.org/draft/2020-12/schema"},
          {"title", t.type_name},
          {"type", "object"},
          {"properties", props}};
}

McapWriter::McapWriter(const std::string& path, McapCompression compression,
                       std::size_t chunk_bytes)
    : path_(path),
      out_(path, std::ios::binary | std::ios::trunc),
      compression_(compression),
      chunk_bytes_(chunk_bytes) {
  if (!out_) throw std::runtime_error(path + ": cannot write");
  out_.write(kMagic, 8);
  std::string body, rec;
  put_str(body, "");  // profile
  put_str(body, "hasel-rig");
  put_record(rec, kHeader, body);
  out_ << rec;
}

McapWriter::~McapWriter() {
  try {
    close();
  } catch (...) {
  }
}

void McapWriter::put_record(std::string& to, uint8_t opcode, const std::string& body) {
  put<uint8_t>(to, opcode);
  put<uint64_t>(to, body.size());
  to += body;
}

uint16_t McapWriter::add_schema(const std::string& name, const std::string& encoding,
                                const std::string& data) {
  std::string body, rec;
  const uint16_t id = next_schema_++;
  put<uint16_t>(body, id);
  put_str(body, name);
  put_str(body, encoding);
  put_str(body, data);
  put_record(rec, kSchema, body);
  out_ << rec;
  return id;
}

uint16_t McapWriter::add_channel(uint16_t schema_id, const std::string& topic,
                                 const std::string& encoding,
                                 const std::map<std::string, std::string>& metadata) {
  std::string body, rec, meta;
  const uint16_t id = next_channel_++;
  put<uint16_t>(body, id);
  put<uint16_t>(body, schema_id);
  put_str(body, topic);
  put_str(body, encoding);
  for (const auto& [k, v] : metadata) {
    put_str(meta, k);
    put_str(meta, v);
  }
  put_str(body, meta);
  put_record(rec, kChannel, body);
  out_ << rec;
  return id;
}

void McapWriter::write_message(uint16_t channel, uint32_t sequence, uint64_t log_time_ns,
                               uint64_t publish_time_ns, const std::string& data) {
  std::string body;
  put<uint16_t>(body, channel);
  put<uint32_t>(body, sequence);
  put<uint64_t>(body, log_time_ns);
  put<uint64_t>(body, publish_time_ns);
  body += data;
  if (chunk_.empty()) chunk_start_ = chunk_end_ = log_time_ns;
  chunk_start_ = std::min(chunk_start_, log_time_ns);
  chunk_end_ = std::max(chunk_end_, log_time_ns);
  put_record(chunk_, kMessage, body);
  ++messages_;
  if (chunk_.size() >= chunk_bytes_) flush_chunk();
}

void McapWriter::flush_chunk() {
  if (chunk_.empty()) return;
  const std::string packed = compress(compression_, chunk_);
  std::string body, rec;
  put<uint64_t>(body, chunk_start_);
  put<uint64_t>(body, chunk_end_);
  put<uint64_t>(body, chunk_.size());
  put<uint32_t>(body, 0);  // uncompressed CRC: 0 = not computed (allowed by the spec)
  put_str(body, compression_name(compression_));
  put<uint64_t>(body, packed.size());
  body += packed;
  put_record(rec, kChunk, body);
  out_ << rec;
  chunk_.clear();
  ++chunks_;
}

void McapWriter::close() {
  if (closed_) return;
  closed_ = true;
  flush_chunk();
  std::string rec, body;
  put<uint32_t>(body, 0);  // data section CRC: not computed
  put_record(rec, kDataEnd, body);
  body.clear();
  put<uint64_t>(body, 0);  // no summary section
  put<uint64_t>(body, 0);
  put<uint32_t>(body, 0);
  put_record(rec, kFooter, body);
  out_ << rec;
  out_.write(kMagic, 8);
  out_.close();
  if (!out_) throw std::runtime_error(path_ + ": write failed");
}

McapExportResult export_mcap(const std::string& recording, const std::string& out,
                             McapCompression compression, std::vector<std::size_t> topics) {
  if (topics.empty()) {
    for (std::size_t t = 0; t < std::size(dds::kAllTopics); ++t) topics.push_back(t);
  }
  const auto samples = read_recorded_samples(recording, topics);
  McapWriter w(out, compression);
  std::map<std::size_t, uint16_t> schema_of;
  std::map<std::pair<std::size_t, std::string>, uint16_t> channel_of;
  std::map<uint16_t, uint32_t> seq;
  McapExportResult r;
  for (const auto& s : samples) {
    const recording::TopicSchema& ts = recording::rig_topic_schemas()[s.topic];
    auto sit = schema_of.find(s.topic);
    if (sit == schema_of.end())
      sit = schema_of
                .emplace(s.topic, w.add_schema(ts.type_name, "jsonschema", json_schema(ts).dump()))
                .first;
    auto cit = channel_of.find({s.topic, s.partition});
    if (cit == channel_of.end()) {
      std::map<std::string, std::string> meta = {{"qos_profile", ts.profile}, {"layer", ts.layer}};
      if (!s.partition.empty()) meta["partition"] = s.partition;
      cit = channel_of
                .emplace(std::make_pair(s.topic, s.partition),
                         w.add_channel(sit->second, ts.topic, "json", meta))
                .first;
      ++r.channels;
    }
    const json j = sample_json(s.topic, s.bytes.data());
    w.write_message(cit->second, seq[cit->second]++,
                    static_cast<uint64_t>(std::max<int64_t>(0, s.rx_time_ns)),
                    static_cast<uint64_t>(std::max<int64_t>(0, s.sample_time_ns)), j.dump());
  }
  w.close();
  r.messages = w.messages();
  r.chunks = w.chunks();
  return r;
}

}  // namespace hasel::observe
