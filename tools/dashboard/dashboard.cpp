#include "dashboard.hpp"

#include <httplib.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <mutex>
#include <stdexcept>
#include <thread>

#include "hasel/observe/sample_json.hpp"
#include "hasel/recording/reader.hpp"
#include "operator_estop.hpp"

namespace hasel::dashboard {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;
using nlohmann::json;

namespace {

constexpr const char* kHost = "127.0.0.1";  // never any other address

int64_t mono_ns() {
  return std::chrono::duration_cast<std::chrono::nanoseconds>(Clock::now().time_since_epoch())
      .count();
}

}  // namespace

std::string default_web_dir() {
  std::error_code ec;
  const fs::path exe = fs::read_symlink("/proc/self/exe", ec);
  if (ec) return "web";
  return (exe.parent_path() / "web").string();
}

// The topics the page shows; nothing else is subscribed to (no lockstep, device or config
// traffic reaches this process): the Observation topic and the heartbeats, or with
// `raw_topics` the rig topics the Observation is made of.
observe::TapOptions shown_topics(const DashboardOptions& o) {
  observe::TapOptions t = o.tap;
  if (!t.topics.empty()) return t;
  if (o.raw_topics) {
    for (const char* name : {"reference", "measurement", "voltage_command", "controller_status",
                             "amplifier_status", "heartbeat"})
      t.topics.push_back(observe::require_topic(name));
  } else {
    t.topics.push_back(observe::require_topic("heartbeat"));
    t.observation = true;
  }
  return t;
}

namespace {

std::unique_ptr<OperatorEStop> make_estop(const DashboardOptions& o) {
  if (!o.estop) return nullptr;
  OperatorEStopOptions e;
  e.domain = o.tap.domain;
  e.tag = o.tap.tag;
  e.security = o.tap.security;  // the same files: the tap's domain configuration is shared
  e.extra_config_xml = o.tap.extra_config_xml;
  e.source = o.estop_source.empty() ? user_source("dashboard") : o.estop_source;
  return std::make_unique<OperatorEStop>(e);
}

// The HTTP server's worker threads.
constexpr std::size_t kWorkers = 64;
// How long a POST waits for the acknowledgements, and then for the amplifiers' ESTOP.
constexpr std::chrono::milliseconds kEStopAckTimeout{2000};

}  // namespace

struct Dashboard::Impl {
  explicit Impl(const DashboardOptions& o)
      : opts(o), state(o.live), tap(shown_topics(o)), estop(make_estop(o)) {
    if (!(opts.update_hz > 0 && opts.update_hz <= 1000))
      throw std::invalid_argument("dashboard: update rate " + std::to_string(opts.update_hz) +
                                  " Hz outside (0, 1000]");
    if (!(opts.poll_ms > 0 && opts.poll_ms <= 1000))
      throw std::invalid_argument("dashboard: poll period " + std::to_string(opts.poll_ms) +
                                  " ms outside (0, 1000]");
    web_dir = opts.web_dir.empty() ? default_web_dir() : opts.web_dir;
    web_ok = fs::exists(fs::path(web_dir) / "index.html");
    if (web_ok && !server.set_mount_point("/", web_dir))
      throw std::runtime_error("dashboard: cannot serve the folder " + web_dir);
    if (!web_ok) {
      server.Get("/", [this](const httplib::Request&, httplib::Response& res) {
        res.status = 503;
        res.set_content("The dashboard page is not built: " + web_dir +
                            "/index.html is missing (the build bundles web/ with npm; see "
                            "docs/observe.md). /api/state and /api/events work.\n",
                        "text/plain");
      });
    }
    // Each open event stream holds a worker for as long as it is open (httplib's default pool
    // has max(8, cores - 1)): with 64 a POST /api/estop does not queue behind a few open tabs.
    server.new_task_queue = [] { return new httplib::ThreadPool(kWorkers); };
    server.Get("/api/info", [this](const httplib::Request&, httplib::Response& res) {
      const json j = {
          {"domain", opts.tap.domain},
          {"tag", opts.tap.tag},
          {"partitions", opts.tap.partitions},
          {"update_hz", opts.update_hz},
          {"decimation_s", opts.live.decimation_s},
          {"capacity", opts.live.capacity},
          {"recording", opts.recording},
          {"source", opts.raw_topics ? "rig topics" : std::string(dds::topic_names::kObservation)},
          {"secured", opts.tap.security.has_value()},
          {"estop", estop != nullptr},
          {"estop_source", estop ? estop->source() : std::string()},
          {"pid", static_cast<long>(getpid())}};
      res.set_content(j.dump(), "application/json");
    });
    server.Get("/api/state", [this](const httplib::Request&, httplib::Response& res) {
      observe::LiveState::Cursor cursor;
      res.set_header("Cache-Control", "no-store");
      res.set_content(state.update(cursor, mono_ns()).dump(), "application/json");
    });
    server.Get("/api/events", [this](const httplib::Request&, httplib::Response& res) {
      auto cursor = std::make_shared<observe::LiveState::Cursor>();
      auto next = std::make_shared<Clock::time_point>(Clock::now());
      const auto period = std::chrono::duration_cast<Clock::duration>(
          std::chrono::duration<double>(1.0 / opts.update_hz));
      res.set_header("Cache-Control", "no-store");
      res.set_header("X-Accel-Buffering", "no");
      res.set_chunked_content_provider(
          "text/event-stream", [this, cursor, next, period](size_t, httplib::DataSink& sink) {
            if (stopping.load()) return false;
            std::this_thread::sleep_until(*next);
            const auto now = Clock::now();
            *next += period;
            if (*next < now) *next = now + period;  // fell behind: no burst to catch up
            if (stopping.load()) return false;
            drain(period / 2);  // what arrived since the last drain (unless one is that recent)
            const std::string msg = "data: " + state.update(*cursor, mono_ns()).dump() + "\n\n";
            return sink.write(msg.data(), msg.size());
          });
    });
    server.Post("/api/estop", [this](const httplib::Request& req, httplib::Response& res) {
      on_estop(req, res);
    });
    if (opts.port == 0) {
      bound_port = server.bind_to_any_port(kHost);
      if (bound_port <= 0) throw std::runtime_error("dashboard: cannot bind a port on 127.0.0.1");
    } else {
      if (!server.bind_to_port(kHost, opts.port))
        throw std::runtime_error("dashboard: cannot bind 127.0.0.1:" + std::to_string(opts.port) +
                                 " (in use?)");
      bound_port = opts.port;
    }
  }

  // Takes what the tap holds into the state, unless another thread drained less than
  // `fresh` ago (or is draining now). One drain at a time: a reader's samples reach the state
  // in order.
  void drain(Clock::duration fresh) {
    std::unique_lock<std::mutex> lock(drain_mutex, std::try_to_lock);
    if (!lock.owns_lock()) return;
    const int64_t now = mono_ns();
    if (now - last_drain_ns.load() < std::chrono::nanoseconds(fresh).count()) return;
    last_drain_ns = now;  // stamped at the start: the next wake-up's test measures from here
    tap.poll([this](const observe::TapSample& s) {
      state.on_sample(s.topic, s.data, s.publication_handle, mono_ns());
    });
    state.end_drain(mono_ns());
  }

  // Whether a request comes from this dashboard's own page: no Origin (not a browser page:
  // curl, a script; browsers send one with every POST), or an Origin equal to http://<Host>
  // where Host names this machine (127.0.0.1, localhost or [::1], any port: an SSH tunnel's
  // local end included). A page of another origin (another port, or a name that resolves to
  // 127.0.0.1: DNS rebinding) is refused.
  static bool own_origin(const httplib::Request& req) {
    const std::string origin = req.get_header_value("Origin");
    if (origin.empty()) return true;
    const std::string host = req.get_header_value("Host");
    std::string name = host;
    if (!host.empty() && host.front() == '[') {
      name = host.substr(0, host.find(']') + 1);  // [::1]:port
    } else if (const auto colon = host.rfind(':'); colon != std::string::npos) {
      name = host.substr(0, colon);
    }
    return (name == "127.0.0.1" || name == "localhost" || name == "[::1]") &&
           origin == "http://" + host;
  }

  // POST /api/estop (dashboard.hpp says what each status means). Every answer is logged.
  void on_estop(const httplib::Request& req, httplib::Response& res) {
    const auto answer = [&](int status, const json& body) {
      // A request's bytes quoted in an error may not be UTF-8: replaced, never a throw.
      const std::string text = body.dump(-1, ' ', false, json::error_handler_t::replace);
      std::fprintf(stderr, "dashboard: POST /api/estop -> %d %s\n", status, text.c_str());
      res.status = status;
      res.set_header("Cache-Control", "no-store");
      res.set_content(text, "application/json");
    };
    if (!estop) {
      answer(403, {{"error",
                    "e-stop refused: this dashboard is read-only (start it with --estop for the "
                    "e-stop button)"}});
      return;
    }
    if (!own_origin(req)) {
      answer(403, {{"error", "e-stop refused: request from origin " +
                                 req.get_header_value("Origin") + ", not this dashboard's page"}});
      return;
    }
    // A body that cannot be read still stops: every actuator (doubt resolves toward 0 V), and
    // the answer says why.
    long actuator = -1;
    std::string reason = "dashboard e-stop button";
    std::string warning;
    try {
      const json body = req.body.empty() ? json::object() : json::parse(req.body);
      if (!body.is_object()) throw std::invalid_argument("the body is not a JSON object");
      for (const auto& [key, v] : body.items()) {
        if (key == "actuator") {
          if (!v.is_number_unsigned() || v.get<uint64_t>() > kMaxActuatorId)
            throw std::invalid_argument("\"actuator\" must be an integer in 0.." +
                                        std::to_string(kMaxActuatorId));
          actuator = static_cast<long>(v.get<uint64_t>());
        } else if (key == "reason") {
          if (!v.is_string()) throw std::invalid_argument("\"reason\" must be a string");
          reason = v.get<std::string>();
        } else {
          throw std::invalid_argument("unknown key \"" + key + "\" (actuator, reason)");
        }
      }
    } catch (const std::exception& e) {
      actuator = -1;
      reason = "dashboard e-stop (request body not understood)";
      warning = std::string("bad request body: ") + e.what() + "; every actuator was stopped";
    }
    try {
      const EStopResult r = estop->send(actuator, true, reason, kEStopAckTimeout);
      const StopConfirmation c = estop->confirm_stopped(actuator, kEStopAckTimeout);
      json stopped = json::array(), not_stopped = json::array(), output = json::object();
      for (const auto& [id, st] : c.amplifiers) {
        if (st.state == hasel_AMPLIFIER_ESTOP) stopped.push_back(id);
        output[std::to_string(id)] = st.output_V;
      }
      for (uint32_t id : c.not_stopped) not_stopped.push_back(id);
      json body = {
          {"source", r.source},         {"actuator", actuator < 0 ? json("all") : json(actuator)},
          {"matched", r.matched},       {"acknowledged", r.acknowledged},
          {"confirmed", c.confirmed},   {"stopped", stopped},
          {"not_stopped", not_stopped}, {"unheard_amplifiers", c.unheard_writers},
          {"output_V", output},         {"error", r.error}};
      if (!warning.empty()) body["warning"] = warning;
      int status = 200;
      if (c.amplifiers.empty()) {
        status = 503;
        body["error"] =
            "e-stop written, but no amplifier reports its status: the stop is held on "
            "the topic for any amplifier that starts while this dashboard runs";
      } else if (!c.confirmed) {
        status = 504;
        body["error"] = "e-stop written, but not every amplifier reported ESTOP within " +
                        std::to_string(kEStopAckTimeout.count()) + " ms" +
                        (r.error.empty() ? std::string() : " (" + r.error + ")");
      }
      answer(status, body);
    } catch (const std::exception& e) {
      answer(500, {{"error", std::string("e-stop failed: ") + e.what()}});
    }
  }

  void read_recorder_losses() {
    if (opts.recording.empty()) return;
    try {
      const recording::RecordingReader r(opts.recording);
      state.set_recorder_losses(r.losses(), opts.recording);
    } catch (const std::exception&) {
      // Not created yet, or between the recorder's writes: keep the last numbers.
    }
  }

  DashboardOptions opts;
  observe::LiveState state;
  observe::Tap tap;
  std::unique_ptr<OperatorEStop> estop;  // the e-stop button's writer; null: read-only
  httplib::Server server;
  std::string web_dir;
  bool web_ok = false;
  int bound_port = 0;
  std::atomic<bool> stopping{false};
  std::mutex drain_mutex;
  std::atomic<int64_t> last_drain_ns{0};
};

Dashboard::Dashboard(const DashboardOptions& options) : impl_(std::make_unique<Impl>(options)) {}

Dashboard::~Dashboard() {
  impl_->stopping = true;
  impl_->server.stop();
}

int Dashboard::port() const { return impl_->bound_port; }

std::string Dashboard::url() const { return "http://127.0.0.1:" + std::to_string(port()) + "/"; }

const observe::LiveState& Dashboard::state() const { return impl_->state; }

void Dashboard::run(const std::atomic<bool>& stop) {
  Impl& d = *impl_;
  std::thread http([&d] { d.server.listen_after_bind(); });
  // Each open event stream drains the tap just before its event; this loop drains it only when
  // no stream did for a poll period (no page open), so an open page adds no wake-ups of its own.
  const auto poll = std::chrono::duration_cast<Clock::duration>(
      std::chrono::duration<double, std::milli>(d.opts.poll_ms));
  auto next_poll = Clock::now();
  auto next_losses = Clock::now();
  while (!stop.load()) {
    d.drain(poll / 2);  // half: a wake-up a little early after a late one still drains
    const auto now = Clock::now();
    if (now >= next_losses) {
      d.read_recorder_losses();
      next_losses = now + std::chrono::seconds(1);
    }
    next_poll += poll;
    if (next_poll < now) next_poll = now;
    std::this_thread::sleep_until(next_poll);
  }
  d.drain(Clock::duration::zero());
  d.stopping = true;
  d.server.stop();
  http.join();
}

}  // namespace hasel::dashboard
