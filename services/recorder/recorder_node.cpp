#include "recorder_node.hpp"

#include <unistd.h>

#include <cstdio>
#include <fstream>
#include <set>
#include <sstream>

#include "hasel/recording/rig_topics.hpp"

namespace hasel::recorder {

using nlohmann::json;

namespace {

std::string key_error(const std::string& source, const std::string& key, const std::string& what) {
  return source + ": key '" + key + "': " + what;
}

int64_t realtime_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(
             std::chrono::system_clock::now().time_since_epoch())
      .count();
}

std::string join(const std::vector<std::string>& v, const char* sep = ",") {
  std::string s;
  for (const auto& x : v) s += (s.empty() ? "" : sep) + x;
  return s;
}

}  // namespace

void apply_config_json(RecorderConfig& c, const json& j, const std::string& source) {
  if (!j.is_object()) throw ConfigError(source + ": expected a JSON object");
  for (const auto& item : j.items()) {
    // Named references, not a structured binding: C++17 lambdas cannot capture those.
    const std::string& k = item.key();
    const json& v = item.value();
    auto str = [&](std::string& dst) {
      if (!v.is_string()) throw ConfigError(key_error(source, k, "expected a string"));
      dst = v.get<std::string>();
    };
    auto integer = [&](auto& dst, long long lo, long long hi) {
      if (!v.is_number_integer()) throw ConfigError(key_error(source, k, "expected an integer"));
      const long long x = v.get<long long>();
      if (x < lo || x > hi) {
        throw ConfigError(key_error(source, k,
                                    "must be in " + std::to_string(lo) + ".." + std::to_string(hi) +
                                        ", got " + std::to_string(x)));
      }
      dst = static_cast<std::remove_reference_t<decltype(dst)>>(x);
    };
    auto strings = [&](std::vector<std::string>& dst) {
      if (!v.is_array()) throw ConfigError(key_error(source, k, "expected an array of strings"));
      dst.clear();
      for (const auto& e : v) {
        if (!e.is_string()) throw ConfigError(key_error(source, k, "expected an array of strings"));
        dst.push_back(e.get<std::string>());
      }
    };
    if (k == "output")
      str(c.output);
    else if (k == "overwrite") {
      if (!v.is_boolean()) throw ConfigError(key_error(source, k, "expected true or false"));
      c.overwrite = v.get<bool>();
    } else if (k == "continue_run") {
      if (!v.is_boolean()) throw ConfigError(key_error(source, k, "expected true or false"));
      c.continue_run = v.get<bool>();
    } else if (k == "domain")
      integer(c.domain, 0, 232);
    else if (k == "tag")
      str(c.tag);
    else if (k == "partitions")
      strings(c.partitions);
    else if (k == "service_name")
      str(c.service_name);
    else if (k == "batch_ms")
      integer(c.batch_ms, 1, 60000);
    else if (k == "batch_rows")
      integer(c.batch_rows, 1, 10000000);
    else if (k == "heartbeat_ms")
      integer(c.heartbeat_ms, 1, 3600000);
    else if (k == "status_ms")
      integer(c.status_ms, 0, 3600000);
    else if (k == "duration_s") {
      if (!v.is_number() || v.get<double>() < 0) {
        throw ConfigError(key_error(source, k, "expected a number >= 0"));
      }
      c.duration_s = v.get<double>();
    } else if (k == "run_config_files")
      strings(c.run_config_files);
    else if (k == "attach_files")
      strings(c.attach_files);
    else if (k == "description" || k == "comment")
      continue;  // free text
    else
      throw ConfigError(key_error(source, k, "unknown key"));
  }
}

RecorderConfig load_config_file(const std::string& path, RecorderConfig base) {
  std::ifstream in(path);
  if (!in) throw ConfigError(path + ": cannot read config file");
  json j;
  try {
    j = json::parse(in);
  } catch (const json::parse_error& e) {
    throw ConfigError(path + ": invalid JSON: " + e.what());
  }
  apply_config_json(base, j, path);
  validate(base, path);
  return base;
}

void validate(const RecorderConfig& c, const std::string& source) {
  if (c.output.empty()) throw ConfigError(key_error(source, "output", "must not be empty"));
  if (c.continue_run && c.overwrite)
    throw ConfigError(key_error(source, "continue_run",
                                "continue_run and overwrite exclude each other (continue the "
                                "run's recording, or replace it)"));
  if (c.domain > 232) throw ConfigError(key_error(source, "domain", "must be in 0..232"));
  auto ok_tag = [](const std::string& t) {
    for (char ch : t) {
      if (!std::isalnum(static_cast<unsigned char>(ch)) && ch != '_' && ch != '.' && ch != '-')
        return false;
    }
    return true;
  };
  if (!ok_tag(c.tag))
    throw ConfigError(key_error(source, "tag", "allowed characters: [A-Za-z0-9_.-]"));
  if (c.service_name.empty() || c.service_name.size() > 63) {
    throw ConfigError(key_error(source, "service_name", "1..63 characters"));
  }
  for (const auto& p : c.partitions) {
    if (p.empty()) throw ConfigError(key_error(source, "partitions", "empty partition name"));
  }
}

namespace {

recording::NextSegment output_of(const RecorderConfig& cfg) {
  if (!cfg.continue_run) return {cfg.output, 1, ""};
  try {
    return recording::next_segment(cfg.output);
  } catch (const recording::RecordingError& e) {
    throw ConfigError(e.what());
  }
}

}  // namespace

RecorderNode::RecorderNode(const RecorderConfig& cfg, Clock::time_point now)
    : cfg_(cfg),
      segment_(output_of(cfg)),
      writer_(segment_.path, recording::rig_topic_schemas(),
              recording::WriterOptions{cfg.overwrite, static_cast<size_t>(cfg.batch_rows),
                                       std::chrono::milliseconds(cfg.batch_ms)}),
      start_(now),
      last_status_(now) {
  char host[256] = {};
  gethostname(host, sizeof host - 1);
  if (segment_.index > 1) {
    // Continues a run whose recorder died: the segment before names the run's previous part.
    writer_.set_meta("segment", std::to_string(segment_.index));
    writer_.set_meta("previous_segment", segment_.previous);
  }
  writer_.set_meta("recorder.domain", std::to_string(cfg.domain));
  writer_.set_meta("recorder.tag", cfg.tag);
  writer_.set_meta("recorder.partitions", join(cfg.partitions));
  writer_.set_meta("recorder.service_name", cfg.service_name);
  writer_.set_meta("recorder.pid", std::to_string(getpid()));
  writer_.set_meta("recorder.host", host);
  writer_.set_meta("recorder.batch_ms", std::to_string(cfg.batch_ms));
  writer_.set_meta("recorder.batch_rows", std::to_string(cfg.batch_rows));
  writer_.set_meta("sample_layout",
                   "one table per topic (topics.sample_table), one column per field");
  run_config_topic_ = recording::rig_topic_index("hasel/sys/run_config");
  if (run_config_topic_) {
    const auto& s = recording::rig_topic_schemas()[*run_config_topic_];
    run_id_field_ = s.field_index("run_id");
    service_field_ = s.field_index("service");
    json_field_ = s.field_index("config_json");
  }
  for (const std::string& f : cfg.run_config_files) {
    std::ifstream in(f);
    if (!in) throw ConfigError(f + ": cannot read run-config file");
    std::stringstream ss;
    ss << in.rdbuf();
    recording::RunConfigRow row;
    row.origin = "file:" + f;
    row.config_json = ss.str();
    row.rx_time_ns = realtime_ns();
    try {
      const json j = json::parse(row.config_json);
      if (j.is_object() && j.contains("run_id") && j["run_id"].is_string())
        row.run_id = j["run_id"];
    } catch (const json::parse_error& e) {
      throw ConfigError(f + ": run-config file is not valid JSON: " + e.what());
    }
    writer_.add_run_config(std::move(row));
  }
  std::set<std::string> stored;
  std::vector<std::string> to_attach = cfg.run_config_files;
  to_attach.insert(to_attach.end(), cfg.attach_files.begin(), cfg.attach_files.end());
  for (const std::string& f : to_attach) {
    try {
      for (const auto& a : recording::attachments_of(f))
        if (stored.insert(a.path).second) writer_.add_file(a);
    } catch (const recording::RecordingError& e) {
      throw ConfigError(e.what());
    }
  }
  flush();
}

void RecorderNode::on_sample(size_t topic_index, const void* sample, int64_t writer,
                             int64_t rx_time_ns, const std::string& partition) {
  recording::Row row = recording::encode_rig_sample(topic_index, sample);
  const auto& schema = writer_.topics()[topic_index];
  losses_.observe(schema.topic, writer, recording::rig_instance_key(topic_index, sample),
                  recording::rig_seq(sample));
  if (run_config_topic_ && topic_index == *run_config_topic_) {
    recording::RunConfigRow c;
    c.origin = "dds";
    c.run_id = std::get<std::string>(row[static_cast<size_t>(run_id_field_)]);
    c.service = std::get<std::string>(row[static_cast<size_t>(service_field_)]);
    c.seq = std::get<int64_t>(row[static_cast<size_t>(seq_field_)]);
    c.sample_time_ns = std::get<int64_t>(row[static_cast<size_t>(time_field_)]);
    c.rx_time_ns = rx_time_ns;
    c.config_json = std::get<std::string>(row[static_cast<size_t>(json_field_)]);
    writer_.add_run_config(std::move(c));
  }
  writer_.append(topic_index, std::move(row), writer, rx_time_ns, partition);
}

void RecorderNode::flush() {
  writer_.set_losses(losses_.streams());
  writer_.flush();
}

bool RecorderNode::maybe_flush(Clock::time_point now) {
  if (!writer_.flush_due(now)) return false;
  flush();
  return true;
}

std::optional<std::string> RecorderNode::maybe_status(Clock::time_point now) {
  if (cfg_.status_ms <= 0 || now - last_status_ < std::chrono::milliseconds(cfg_.status_ms)) {
    return std::nullopt;
  }
  std::string s = status_line(now);
  const double dt = std::chrono::duration<double>(now - last_status_).count();
  char rate[64];
  std::snprintf(rate, sizeof rate, " (%.0f samples/s)",
                dt > 0 ? double(received() - received_at_last_status_) / dt : 0.0);
  s += rate;
  last_status_ = now;
  received_at_last_status_ = received();
  return s;
}

std::string RecorderNode::status_line(Clock::time_point now) const {
  size_t topics = 0;
  for (uint64_t n : writer_.rows_per_topic()) topics += n > 0;
  char buf[512];
  std::snprintf(buf, sizeof buf,
                "recorder: %.1f s, %llu samples, %llu written in %llu batches, %zu pending, "
                "%zu topics, %zu streams, %llu lost",
                std::chrono::duration<double>(now - start_).count(),
                static_cast<unsigned long long>(received()),
                static_cast<unsigned long long>(writer_.rows_written()),
                static_cast<unsigned long long>(writer_.batches_written()), writer_.pending(),
                topics, losses_.streams().size(),
                static_cast<unsigned long long>(losses_.total_lost()));
  return buf;
}

std::string RecorderNode::final_report(Clock::time_point now) const {
  std::string out = "recorder: " + writer_.path() + "\n";
  char buf[256];
  for (size_t i = 0; i < writer_.topics().size(); ++i) {
    if (writer_.rows_per_topic()[i] == 0) continue;
    std::snprintf(buf, sizeof buf, "  %-30s %10llu samples\n", writer_.topics()[i].topic.c_str(),
                  static_cast<unsigned long long>(writer_.rows_per_topic()[i]));
    out += buf;
  }
  const double dt = std::chrono::duration<double>(now - start_).count();
  std::snprintf(buf, sizeof buf, "  %llu samples in %.2f s (%.0f/s), %llu batches\n",
                static_cast<unsigned long long>(writer_.rows_written()), dt,
                dt > 0 ? double(writer_.rows_written()) / dt : 0.0,
                static_cast<unsigned long long>(writer_.batches_written()));
  out += buf;
  out += "losses (sequence gaps per topic, writer and instance):\n";
  out += losses_.report(false);
  return out;
}

void RecorderNode::close() {
  if (closed_) return;
  closed_ = true;
  flush();
  writer_.close();
}

}  // namespace hasel::recorder
