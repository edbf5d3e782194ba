#include "foxglove_bridge.hpp"

#include <algorithm>
#include <chrono>
#include <cstring>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <set>
#include <stdexcept>
#include <thread>
#include <websocketpp/config/asio_no_tls.hpp>
#include <websocketpp/server.hpp>

#include "hasel/dds/topics.hpp"
#include "hasel/observe/mcap.hpp"
#include "hasel/observe/sample_json.hpp"
#include "hasel/recording/rig_topics.hpp"

namespace hasel::dashboard {

using nlohmann::json;
using Server = websocketpp::server<websocketpp::config::asio>;
using Hdl = websocketpp::connection_hdl;
using Clock = std::chrono::steady_clock;

namespace {
constexpr const char* kSubprotocol = "foxglove.websocket.v1";
uint32_t channel_id(std::size_t topic) { return static_cast<uint32_t>(topic + 1); }
}  // namespace

struct FoxgloveBridge::Impl {
  explicit Impl(const FoxgloveOptions& o) : opts(o), tap(o.tap) {
    server.clear_access_channels(websocketpp::log::alevel::all);
    server.clear_error_channels(websocketpp::log::elevel::all);
    server.init_asio();
    server.set_reuse_addr(true);
    server.set_validate_handler([this](Hdl h) {
      auto con = server.get_con_from_hdl(h);
      for (const auto& p : con->get_requested_subprotocols()) {
        if (p == kSubprotocol) {
          con->select_subprotocol(kSubprotocol);
          return true;
        }
      }
      return false;  // not a Foxglove client
    });
    server.set_open_handler([this](Hdl h) { on_open(h); });
    server.set_close_handler([this](Hdl h) {
      std::lock_guard<std::mutex> lock(mutex);
      clients.erase(h);
    });
    server.set_message_handler([this](Hdl h, Server::message_ptr m) { on_message(h, m); });
    asio::ip::tcp::endpoint ep(asio::ip::make_address("127.0.0.1"),
                               static_cast<unsigned short>(o.port));
    websocketpp::lib::error_code ec;
    server.listen(ep, ec);
    if (ec)
      throw std::runtime_error("foxglove: cannot listen on 127.0.0.1:" + std::to_string(o.port) +
                               ": " + ec.message());
    server.start_accept(ec);
    if (ec) throw std::runtime_error("foxglove: accept: " + ec.message());
    asio::error_code aec;
    bound_port = server.get_local_endpoint(aec).port();
    if (aec) throw std::runtime_error("foxglove: local endpoint: " + aec.message());
    json chans = json::array();
    const auto& schemas = recording::rig_topic_schemas();
    for (std::size_t t = 0; t < schemas.size(); ++t) {
      if (!o.tap.topics.empty() &&
          std::find(o.tap.topics.begin(), o.tap.topics.end(), t) == o.tap.topics.end())
        continue;
      chans.push_back({{"id", channel_id(t)},
                       {"topic", schemas[t].topic},
                       {"encoding", "json"},
                       {"schemaName", schemas[t].type_name},
                       {"schema", observe::json_schema(schemas[t]).dump()},
                       {"schemaEncoding", "jsonschema"}});
    }
    advertise = json{{"op", "advertise"}, {"channels", chans}}.dump();
  }

  void on_open(Hdl h) {
    const json info = {{"op", "serverInfo"},
                       {"name", "hasel foxglove (domain " + std::to_string(opts.tap.domain) + ")"},
                       {"capabilities", json::array()},
                       {"supportedEncodings", json::array({"json"})},
                       {"metadata", json::object()}};
    {
      std::lock_guard<std::mutex> lock(mutex);
      clients[h];
    }
    websocketpp::lib::error_code ec;
    server.send(h, info.dump(), websocketpp::frame::opcode::text, ec);
    server.send(h, advertise, websocketpp::frame::opcode::text, ec);
  }

  void on_message(Hdl h, const Server::message_ptr& m) {
    if (m->get_opcode() != websocketpp::frame::opcode::text) return;
    const json j = json::parse(m->get_payload(), nullptr, false);
    if (!j.is_object()) return;
    std::lock_guard<std::mutex> lock(mutex);
    auto& subs = clients[h];
    const std::string op = j.value("op", "");
    if (op == "subscribe" && j.contains("subscriptions")) {
      for (const auto& s : j["subscriptions"])
        subs[s.value("channelId", 0u)].insert(s.value("id", 0u));
    } else if (op == "unsubscribe" && j.contains("subscriptionIds")) {
      for (const auto& id : j["subscriptionIds"]) {
        for (auto& [ch, ids] : subs) ids.erase(id.get<uint32_t>());
      }
    }
  }

  // Called from the poll thread; frames are sent on the asio thread.
  void publish(const observe::TapSample& s) {
    std::vector<std::pair<Hdl, uint32_t>> targets;
    {
      std::lock_guard<std::mutex> lock(mutex);
      for (auto& [h, subs] : clients) {
        auto it = subs.find(channel_id(s.topic));
        if (it == subs.end()) continue;
        for (uint32_t id : it->second) targets.emplace_back(h, id);
      }
    }
    if (targets.empty()) return;
    const std::string payload = observe::sample_json(s.topic, s.data).dump();
    int64_t t;
    std::memcpy(&t, static_cast<const char*>(s.data) + 8, sizeof t);  // sample_time_ns
    const uint64_t ts = static_cast<uint64_t>(std::max<int64_t>(0, t));
    for (const auto& target : targets) {
      // A named copy, not a structured binding: C++17 lambdas cannot capture those.
      const auto h = target.first;
      const auto id = target.second;
      auto frame = std::make_shared<std::string>();
      frame->push_back('\x01');
      frame->append(reinterpret_cast<const char*>(&id), 4);
      frame->append(reinterpret_cast<const char*>(&ts), 8);
      *frame += payload;
      asio::post(server.get_io_service(), [this, h, frame] {
        websocketpp::lib::error_code ec;
        server.send(h, frame->data(), frame->size(), websocketpp::frame::opcode::binary, ec);
        if (!ec) ++sent;
      });
    }
  }

  FoxgloveOptions opts;
  observe::Tap tap;
  Server server;
  int bound_port = 0;
  std::string advertise;
  std::mutex mutex;
  std::map<Hdl, std::map<uint32_t, std::set<uint32_t>>, std::owner_less<Hdl>> clients;
  std::atomic<uint64_t> sent{0};
};

FoxgloveBridge::FoxgloveBridge(const FoxgloveOptions& options)
    : impl_(std::make_unique<Impl>(options)) {}
FoxgloveBridge::~FoxgloveBridge() = default;
int FoxgloveBridge::port() const { return impl_->bound_port; }
std::string FoxgloveBridge::url() const { return "ws://127.0.0.1:" + std::to_string(port()); }
uint64_t FoxgloveBridge::sent() const { return impl_->sent.load(); }

void FoxgloveBridge::run(const std::atomic<bool>& stop) {
  Impl& d = *impl_;
  std::thread io([&d] { d.server.run(); });
  const auto poll = std::chrono::duration_cast<Clock::duration>(
      std::chrono::duration<double, std::milli>(d.opts.poll_ms));
  while (!stop.load()) {
    d.tap.poll([&d](const observe::TapSample& s) { d.publish(s); });
    std::this_thread::sleep_for(poll);
  }
  asio::post(d.server.get_io_service(), [&d] {
    websocketpp::lib::error_code ec;
    d.server.stop_listening(ec);
    std::lock_guard<std::mutex> lock(d.mutex);
    for (auto& [h, subs] : d.clients)
      d.server.close(h, websocketpp::close::status::going_away, "stopping", ec);
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  d.server.stop();
  io.join();
}

}  // namespace hasel::dashboard
