#include "hasel/observe/discovery.hpp"

#include <dds/dds.h>

#include <algorithm>
#include <cstdio>
#include <map>
#include <sstream>
#include <thread>

#include "hasel/dds/error.hpp"
#include "hasel/dds/qos.hpp"

namespace hasel::observe {

using nlohmann::json;

namespace {

std::string guid_text(const dds_guid_t& g) {
  char buf[40];
  char* p = buf;
  for (int i = 0; i < 16; ++i) {
    p += std::snprintf(p, 3, "%02x", g.v[i]);
    if (i == 3 || i == 7 || i == 11) *p++ = ':';
  }
  *p = '\0';
  return buf;
}

std::string prop(const dds_qos_t* q, const char* name) {
  char* v = nullptr;
  if (q != nullptr && dds_qget_prop(q, name, &v) && v != nullptr) {
    std::string s = v;
    dds_free(v);
    return s;
  }
  return {};
}

std::vector<std::string> partitions_of(const dds_qos_t* q) {
  std::vector<std::string> out;
  uint32_t n = 0;
  char** ps = nullptr;
  if (q != nullptr && dds_qget_partition(q, &n, &ps)) {
    for (uint32_t i = 0; i < n; ++i) {
      if (ps[i] != nullptr && *ps[i] != '\0') out.emplace_back(ps[i]);
      dds_free(ps[i]);
    }
    dds_free(ps);
  }
  return out;
}

// Reads (without taking) every sample of a built-in topic reader, calling fn(sample).
template <typename S, typename Fn>
void read_all(dds_entity_t reader, Fn fn) {
  constexpr size_t kMax = 4096;
  std::vector<void*> buf(kMax, nullptr);
  std::vector<dds_sample_info_t> info(kMax);
  const dds_return_t n = dds_read(reader, buf.data(), info.data(), kMax, kMax);
  dds::check(n, "dds_read (built-in topic)");
  for (dds_return_t i = 0; i < n; ++i) {
    if (info[i].valid_data && info[i].instance_state == DDS_ALIVE_INSTANCE_STATE)
      fn(*static_cast<const S*>(buf[i]));
  }
  if (n > 0) dds_return_loan(reader, buf.data(), n);
}

}  // namespace

std::size_t DomainView::writers() const {
  std::size_t n = 0;
  for (const auto& p : participants)
    for (const auto& e : p.endpoints) n += e.writer ? 1 : 0;
  return n;
}

std::size_t DomainView::readers() const {
  std::size_t n = 0;
  for (const auto& p : participants)
    for (const auto& e : p.endpoints) n += e.writer ? 0 : 1;
  return n;
}

json DomainView::to_json() const {
  json ps = json::array();
  for (const auto& p : participants) {
    json eps = json::array();
    for (const auto& e : p.endpoints) {
      eps.push_back({{"kind", e.writer ? "writer" : "reader"},
                     {"topic", e.topic},
                     {"type", e.type},
                     {"partitions", e.partitions},
                     {"qos", e.qos},
                     {"guid", e.guid}});
    }
    ps.push_back({{"guid", p.guid},
                  {"process", p.process},
                  {"pid", p.pid},
                  {"host", p.host},
                  {"self", p.self},
                  {"endpoints", eps}});
  }
  return {{"participants", ps}};
}

std::string DomainView::to_text() const {
  std::ostringstream o;
  o << participants.size() << " participants, " << writers() << " writers, " << readers()
    << " readers\n";
  for (const auto& p : participants) {
    o << "\nparticipant " << (p.process.empty() ? "?" : p.process) << " pid " << p.pid << " on "
      << (p.host.empty() ? "?" : p.host) << (p.self ? " (this tool)" : "") << "  " << p.guid
      << "\n";
    for (const auto& e : p.endpoints) {
      std::string parts;
      for (const auto& s : e.partitions) parts += (parts.empty() ? "" : ",") + s;
      o << "  " << (e.writer ? "W " : "R ") << e.topic << "  [" << e.type << "]"
        << "  partition " << (parts.empty() ? "(default)" : parts) << "\n      qos " << e.qos
        << "\n";
    }
  }
  return o.str();
}

DomainView discover(const TapOptions& options, std::chrono::milliseconds settle) {
  dds::DomainParticipant pp = make_observer_participant(options);
  const dds_entity_t preader =
      dds_create_reader(pp.handle(), DDS_BUILTIN_TOPIC_DCPSPARTICIPANT, nullptr, nullptr);
  dds::check(preader, "dds_create_reader (DCPSParticipant)");
  const dds_entity_t wreader =
      dds_create_reader(pp.handle(), DDS_BUILTIN_TOPIC_DCPSPUBLICATION, nullptr, nullptr);
  dds::check(wreader, "dds_create_reader (DCPSPublication)");
  const dds_entity_t rreader =
      dds_create_reader(pp.handle(), DDS_BUILTIN_TOPIC_DCPSSUBSCRIPTION, nullptr, nullptr);
  dds::check(rreader, "dds_create_reader (DCPSSubscription)");
  std::this_thread::sleep_for(settle);

  dds_guid_t self_guid;
  dds::check(dds_get_guid(pp.handle(), &self_guid), "dds_get_guid");
  const std::string self = guid_text(self_guid);

  std::map<std::string, Participant> by_guid;
  read_all<dds_builtintopic_participant_t>(preader, [&](const dds_builtintopic_participant_t& s) {
    Participant p;
    p.guid = guid_text(s.key);
    p.process = prop(s.qos, "__ProcessName");
    p.host = prop(s.qos, "__Hostname");
    const std::string pid = prop(s.qos, "__Pid");
    p.pid = pid.empty() ? 0 : std::strtol(pid.c_str(), nullptr, 10);
    p.self = p.guid == self;
    by_guid[p.guid] = p;
  });
  const auto add = [&](const dds_builtintopic_endpoint_t& s, bool writer) {
    Endpoint e;
    e.guid = guid_text(s.key);
    e.participant_guid = guid_text(s.participant_key);
    e.writer = writer;
    e.topic = s.topic_name != nullptr ? s.topic_name : "";
    e.type = s.type_name != nullptr ? s.type_name : "";
    e.partitions = partitions_of(s.qos);
    if (s.qos != nullptr) e.qos = dds::Qos::from_c(s.qos).to_string();
    Participant& p = by_guid[e.participant_guid];
    if (p.guid.empty()) p.guid = e.participant_guid;
    p.endpoints.push_back(std::move(e));
  };
  read_all<dds_builtintopic_endpoint_t>(wreader, [&](const auto& s) { add(s, true); });
  read_all<dds_builtintopic_endpoint_t>(rreader, [&](const auto& s) { add(s, false); });

  DomainView view;
  for (auto& [g, p] : by_guid) {
    std::sort(p.endpoints.begin(), p.endpoints.end(), [](const Endpoint& a, const Endpoint& b) {
      return std::tie(a.topic, a.writer, a.guid) < std::tie(b.topic, b.writer, b.guid);
    });
    view.participants.push_back(std::move(p));
  }
  std::sort(view.participants.begin(), view.participants.end(),
            [](const Participant& a, const Participant& b) {
              return std::tie(a.process, a.pid, a.guid) < std::tie(b.process, b.pid, b.guid);
            });
  for (dds_entity_t r : {preader, wreader, rreader}) dds_delete(r);
  return view;
}

}  // namespace hasel::observe
