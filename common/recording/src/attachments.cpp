#include "hasel/recording/attachments.hpp"

#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "hasel/recording/schema.hpp"

namespace hasel::recording {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

std::string role_of(const std::string& content) {
  const json j = json::parse(content, nullptr, false);
  if (!j.is_object() || !j.contains("schema") || !j["schema"].is_string()) return "file";
  const std::string s = j["schema"];
  for (const auto& [prefix, role] :
       {std::pair<const char*, const char*>{"hasel-services/", "run_config"},
        {"hasel-scenario/", "scenario"},
        {"hasel-controller/", "controller"},
        {"hasel-model", "model"},
        {"hasel-deployment/", "deployment"}}) {
    if (s.rfind(prefix, 0) == 0) return role;
  }
  return "file";
}

void collect(const std::string& path, std::set<std::string>& seen, std::vector<AttachedFile>& out) {
  const std::string abs = fs::absolute(path).lexically_normal().string();
  if (!seen.insert(abs).second) return;
  out.push_back(read_attachment(abs));
  const json j = json::parse(out.back().content, nullptr, false);
  if (!j.is_object()) return;
  const fs::path dir = fs::path(abs).parent_path();
  const auto named = [&](const json& obj, const std::string& where) {
    for (const char* k : {"scenario", "controller_file", "model", "model_file"}) {
      if (!obj.contains(k) || !obj[k].is_string()) continue;
      const std::string v = obj[k];
      if (v.empty()) continue;
      const fs::path p = fs::path(v).is_absolute() ? fs::path(v) : dir / v;
      if (!fs::exists(p))
        throw RecordingError(abs + ": key '" + where + k + "': " + p.string() + " does not exist");
      collect(p.string(), seen, out);
    }
  };
  named(j, "");
  for (const auto& [key, v] : j.items())
    if (v.is_object()) named(v, key + ".");
}

}  // namespace

AttachedFile read_attachment(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw RecordingError(path + ": cannot read the file to store in the recording");
  std::stringstream ss;
  ss << in.rdbuf();
  AttachedFile f;
  f.path = fs::absolute(path).lexically_normal().string();
  f.content = ss.str();
  f.role = role_of(f.content);
  return f;
}

std::vector<AttachedFile> attachments_of(const std::string& path) {
  std::set<std::string> seen;
  std::vector<AttachedFile> out;
  collect(path, seen, out);
  return out;
}

}  // namespace hasel::recording
