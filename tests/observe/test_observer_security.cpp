// The read-only tools on a domain under DDS Security: they join as identity `observer` of
// `hasel security init` (observe::observer_security), see what secured writers publish, and
// may write nothing; the dashboard shows the Observation a secured recorder publishes.
//
// Domain ids (wire): 86 (a tap and a writer), 88 (recorder, writer, dashboard), 48 (the
// dashboard's e-stop and a reader under the amplifier's identity, local id 49). A process
// holds one configuration per domain id, so the test's writers run under local ids 87 and 89
// with ExternalDomainId 86 and 88. Loopback only, a tag per test and process.
#include <gtest/gtest.h>
#include <httplib.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <map>
#include <mutex>
#include <string>
#include <thread>

#include "dashboard.hpp"
#include "hasel/dds/dds.hpp"
#include "hasel/dds/security.hpp"
#include "hasel/deploy/process.hpp"
#include "hasel/observe/sample_json.hpp"
#include "hasel/observe/tap.hpp"
#include "operator_estop.hpp"

namespace fs = std::filesystem;
using namespace hasel;
using Clock = std::chrono::steady_clock;

namespace {

constexpr int64_t kMs = 1'000'000;

fs::path make_material(const std::string& name) {
  const fs::path dir =
      fs::temp_directory_path() / ("hasel_obs_sec_" + name + "_" + std::to_string(getpid()));
  fs::remove_all(dir);
  fs::remove_all(dir.string() + "-ca");
  const std::string cmd = std::string(HASEL_CLI_EXE) + " security init " + dir.string() + " >" +
                          dir.string() + ".log 2>&1";
  EXPECT_EQ(std::system(cmd.c_str()), 0) << cmd;
  return dir;
}

void remove_material(const fs::path& dir) {
  fs::remove_all(dir);
  fs::remove_all(dir.string() + "-ca");
  fs::remove(dir.string() + ".log");
}

// A secured participant of identity `identity` under local id `local` on wire domain `wire`.
dds::DomainParticipant secured(uint32_t local, uint32_t wire, const std::string& tag,
                               const fs::path& dir, const std::string& identity) {
  dds::LoopbackOptions o;
  o.tag = tag;
  o.external_domain_id = wire;
  o.security = dds::security_files(dir.string(), identity);
  return dds::make_loopback_participant(local, o);
}

msg::Measurement measurement(uint32_t actuator, uint64_t k) {
  msg::Measurement m{};
  m.seq = k;
  m.sample_time_ns = m.source_time_ns = static_cast<int64_t>(k) * kMs;
  m.actuator_id = actuator;
  m.q_m = 1e-3 + 1e-6 * static_cast<double>(k);
  m.v_monitor_V = 5000.0 + static_cast<double>(k);
  m.i_A = 1e-5 * static_cast<double>(k);
  return m;
}

bool refused(const std::function<void()>& f) {
  try {
    f();
  } catch (const dds::Error& e) {
    return e.code() == DDS_RETCODE_NOT_ALLOWED_BY_SECURITY;
  }
  return false;
}

}  // namespace

TEST(ObserverSecurity, FindsTheObserverIdentityAndNamesWhatIsMissing) {
  unsetenv(dds::kSecurityDirEnv);
  EXPECT_FALSE(observe::observer_security("").has_value());
  const fs::path dir = make_material("identity");
  const auto f = observe::observer_security(dir.string());
  ASSERT_TRUE(f.has_value());
  EXPECT_EQ(f->identity_certificate, (dir / "observer" / "cert.pem").string());
  setenv(dds::kSecurityDirEnv, dir.c_str(), 1);
  const auto e = observe::observer_security("");
  unsetenv(dds::kSecurityDirEnv);
  ASSERT_TRUE(e.has_value());
  EXPECT_EQ(e->private_key, f->private_key);
  const fs::path empty =
      fs::temp_directory_path() / ("hasel_obs_sec_empty_" + std::to_string(getpid()));
  fs::create_directories(empty);
  try {
    observe::observer_security(empty.string());
    ADD_FAILURE() << "no material, no error";
  } catch (const dds::Error& err) {
    EXPECT_NE(std::string(err.what()).find("observer"), std::string::npos) << err.what();
    EXPECT_NE(std::string(err.what()).find("hasel security init"), std::string::npos) << err.what();
  }
  fs::remove_all(empty);
  remove_material(dir);
}

// A secured writer (identity sensor_acquisition) and the tap of the read-only tools (identity
// observer): the samples arrive unchanged; every writer the observer tries is refused.
TEST(ObserverSecurity, SecuredObserverSeesASecuredWriterAndCannotWrite) {
  const fs::path dir = make_material("tap");
  const std::string tag = "obs-sec-tap-" + std::to_string(getpid());
  observe::TapOptions t;
  t.domain = 86;
  t.tag = tag;
  t.topics = {observe::require_topic("measurement")};
  t.security = observe::observer_security(dir.string());
  observe::Tap tap(t);
  auto wp = secured(87, 86, tag, dir, "sensor_acquisition");
  dds::Topic<msg::Measurement> wt(wp);
  dds::DataWriter<msg::Measurement> w(wp, wt, dds::topic_qos<msg::Measurement>());
  ASSERT_TRUE(w.wait_for_readers(1, std::chrono::seconds(60)))
      << "the observer's reader never matched the secured writer";
  std::map<uint64_t, double> got;
  for (uint64_t k = 0; k < 200 && got.size() < 50; ++k) {
    w.write(measurement(0, k));
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
    tap.poll([&](const observe::TapSample& s) {
      const auto& m = *static_cast<const msg::Measurement*>(s.data);
      got[m.seq] = m.q_m;
    });
  }
  EXPECT_GE(got.size(), 50u) << "the secured observer received too little";
  for (const auto& [seq, q] : got) EXPECT_EQ(q, measurement(0, seq).q_m) << seq;

  // The observer identity holds no publish grant: Cyclone refuses its writers locally.
  dds::DomainParticipant& p = tap.participant();
  dds::Topic<msg::VoltageCommand> tv(p);
  dds::Topic<msg::DacCommand> td(p);
  dds::Topic<msg::EStop> te(p);
  dds::Topic<msg::Heartbeat> th(p);
  dds::Topic<msg::RunConfig> tr(p);
  dds::Topic<msg::Observation> to(p);
  EXPECT_TRUE(refused([&] { dds::DataWriter<msg::VoltageCommand> x(p, tv); }));
  EXPECT_TRUE(refused(
      [&] { dds::DataWriter<msg::DacCommand> x(p, td, dds::topic_qos<msg::DacCommand>("sim")); }));
  EXPECT_TRUE(refused([&] { dds::DataWriter<msg::EStop> x(p, te); }));
  EXPECT_TRUE(refused([&] { dds::DataWriter<msg::Heartbeat> x(p, th); }));
  EXPECT_TRUE(refused([&] { dds::DataWriter<msg::RunConfig> x(p, tr); }));
  EXPECT_TRUE(refused([&] { dds::DataWriter<msg::Observation> x(p, to); }));
  remove_material(dir);
}

// A secured recorder (HASEL_SECURITY_DIR, identity recorder) publishes the Observation of what
// a secured writer sends; `hasel dashboard --security` (the Dashboard, identity observer)
// shows it: the recorder's heartbeat, the trace points equal to the written Measurements, the
// last one as the latest value.
TEST(ObserverSecurity, SecuredDashboardShowsTheSecuredRecordersObservation) {
  const fs::path dir = make_material("dash");
  const std::string tag = "obs-sec-dash-" + std::to_string(getpid());
  const fs::path db = dir.string() + "_rec.db";
  fs::remove(db);
  deploy::ProcessSpec spec;
  spec.name = "recorder";
  spec.exe = HASEL_RECORDER_EXE;
  spec.args = {"--domain", "88", "--tag", tag, "-o", db.string(), "--status-ms", "0"};
  spec.env = {{dds::kSecurityDirEnv, dir.string()}};
  spec.log_file = dir.string() + "_recorder.log";
  deploy::ChildProcess recorder(spec);

  dashboard::DashboardOptions o;
  o.tap.domain = 88;
  o.tap.tag = tag;
  o.tap.security = observe::observer_security(dir.string());
  dashboard::Dashboard d(o);
  std::atomic<bool> stop{false};
  std::thread serve([&] { d.run(stop); });

  auto wp = secured(89, 88, tag, dir, "sensor_acquisition");
  dds::Topic<msg::Measurement> wt(wp);
  dds::DataWriter<msg::Measurement> w(wp, wt, dds::topic_qos<msg::Measurement>());
  const bool matched = w.wait_for_readers(1, std::chrono::seconds(60));
  // The recorder's Observation writer and the dashboard's reader match on their own time.
  const auto shown = [&](const std::function<bool(const nlohmann::json&)>& ok, double s) {
    const auto end = Clock::now() + std::chrono::duration<double>(s);
    while (Clock::now() < end) {
      observe::LiveState::Cursor c;
      if (ok(d.state().update(c, 0))) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    return false;
  };
  const bool recorder_listed = shown(
      [](const nlohmann::json& u) {
        for (const auto& s : u["services"])
          if (s["service"] == "recorder") return true;
        return false;
      },
      60);
  constexpr uint64_t kN = 1000;
  if (matched) {
    for (uint64_t k = 0; k < kN; ++k) {
      w.write(measurement(4, k));
      std::this_thread::sleep_for(std::chrono::milliseconds(1));
    }
  }
  const bool last_shown =
      matched && shown(
                     [](const nlohmann::json& u) {
                       const auto& a = u["actuators"];
                       return a.contains("4") &&
                              a["4"]["latest"].contains("hasel/eng/measurement") &&
                              a["4"]["latest"]["hasel/eng/measurement"]["seq"] == kN - 1;
                     },
                     20);
  const auto trace = d.state().trace(4);
  stop = true;
  serve.join();
  recorder.stop();
  const std::string log = deploy::read_file(spec.log_file);
  ASSERT_TRUE(matched) << "the recorder never matched the secured writer\n" << log;
  EXPECT_TRUE(recorder_listed) << "the recorder's heartbeat never reached the dashboard\n" << log;
  EXPECT_TRUE(last_shown) << "the last Measurement never reached the dashboard\n" << log;
  EXPECT_EQ(log.find("do not grant"), std::string::npos) << log;
  // 5 ms decimation over 1 s of sample time: 200 points if the recorder lost nothing.
  EXPECT_GE(trace.size(), 150u);
  for (std::size_t i = 0; i < trace.size(); ++i) {
    const auto k = static_cast<uint64_t>(trace[i].t_ns / kMs);
    const msg::Measurement m = measurement(4, k);
    EXPECT_EQ(trace[i].t_ns, m.sample_time_ns);
    EXPECT_EQ(trace[i].q_m, m.q_m) << k;
    EXPECT_EQ(trace[i].v_monitor_V, m.v_monitor_V) << k;
    EXPECT_EQ(trace[i].i_A, m.i_A) << k;
    if (i > 0) {
      EXPECT_GE(trace[i].t_ns - trace[i - 1].t_ns, 5 * kMs);
    }
  }
  fs::remove(db);
  fs::remove(spec.log_file);
  remove_material(dir);
}

// `hasel dashboard --estop --security DIR`: the dashboard joins as identity operator, and its
// button's EStop (POST /api/estop) reaches a secured reader under the amplifier's identity,
// latched, for all actuators, from source dashboard-test. The answer waits for the amplifiers'
// own status: 503 while none reports a status, 504 while the one there stays ACTIVE, 200 once
// it reports ESTOP for this stop (the test's amplifier answers only stops newer than those
// already held). A body that cannot be read stops every actuator too. The same dashboard
// under the observer identity cannot start: its EStop writer is refused.
TEST(ObserverSecurity, SecuredDashboardEStopIsWrittenAsOperator) {
  const fs::path dir = make_material("estop");
  const std::string tag = "obs-sec-estop-" + std::to_string(getpid());
  dashboard::DashboardOptions o;
  o.tap.domain = 48;
  o.tap.tag = tag;
  o.estop = true;
  o.tap.security = observe::observer_security(dir.string());
  try {
    dashboard::Dashboard refused_dashboard(o);
    ADD_FAILURE() << "a dashboard with the e-stop button started under the observer identity";
  } catch (const dds::Error& e) {
    EXPECT_EQ(e.code(), DDS_RETCODE_NOT_ALLOWED_BY_SECURITY) << e.what();
  }
  o.tap.security = dashboard::operator_security(dir.string());
  ASSERT_TRUE(o.tap.security.has_value());
  EXPECT_EQ(o.tap.security->identity_certificate, (dir / "operator" / "cert.pem").string());
  o.estop_source = "dashboard-test";
  dashboard::Dashboard d(o);
  std::atomic<bool> stop{false};
  std::thread serve([&] { d.run(stop); });
  httplib::Client http("127.0.0.1", d.port());
  http.set_read_timeout(30, 0);
  const auto post = [&](int& status) {
    const auto res = http.Post("/api/estop", R"({"reason": "secured test"})", "application/json");
    status = res ? res->status : -1;
    return res ? nlohmann::json::parse(res->body) : nlohmann::json::object();
  };

  // No amplifier yet: written, nobody confirms.
  int no_amplifier = 0;
  const nlohmann::json none = post(no_amplifier);

  // The amplifier's side: an EStop reader and an AmplifierStatus writer (actuator 0, ACTIVE).
  auto ap = secured(49, 48, tag, dir, "amplifier_output");
  dds::Topic<msg::EStop> et(ap);
  dds::DataReader<msg::EStop> er(ap, et);
  dds::Topic<msg::AmplifierStatus> st(ap);
  dds::DataWriter<msg::AmplifierStatus> sw(ap, st);
  msg::AmplifierStatus status{};
  status.actuator_id = 0;
  status.state = hasel_AMPLIFIER_ACTIVE;
  status.output_V = 3000;
  sw.write(status);
  const bool matched = er.wait_for_writers(1, std::chrono::seconds(60)) &&
                       sw.wait_for_readers(1, std::chrono::seconds(60));
  int never_stopped = 0;
  const nlohmann::json active = matched ? post(never_stopped) : nlohmann::json::object();

  // The stops of the first two POSTs (held on the topic, and the second's) arrive first; only
  // a later one is answered.
  std::vector<msg::EStop> got;
  const auto drain_until = Clock::now() + std::chrono::seconds(10);
  while (got.size() < 2 && Clock::now() < drain_until) {
    for (const auto& e : er.take()) got.push_back(e);
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  uint64_t answered_after = 0;
  for (const auto& e : got) answered_after = std::max(answered_after, e.seq);
  std::mutex got_mutex;
  std::atomic<bool> answering{true};
  std::thread amplifier([&] {
    while (answering) {
      for (const auto& e : er.take()) {
        const std::lock_guard<std::mutex> lock(got_mutex);
        got.push_back(e);
        if (e.latched && e.seq > answered_after) {
          status.state = hasel_AMPLIFIER_ESTOP;
          status.output_V = 0;
          sw.write(status);
        }
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
  });
  int confirmed = 0;
  const nlohmann::json answer = matched ? post(confirmed) : nlohmann::json::object();
  // A body that cannot be read still stops every actuator, and says why.
  const auto bad = http.Post("/api/estop", R"({"actuator": "one"})", "application/json");
  answering = false;
  amplifier.join();
  stop = true;
  serve.join();

  EXPECT_EQ(no_amplifier, 503) << none.dump();
  EXPECT_EQ(none["confirmed"], false);
  ASSERT_TRUE(matched) << "the amplifier side never matched the dashboard";
  EXPECT_EQ(never_stopped, 504) << active.dump();
  EXPECT_EQ(active["acknowledged"], true) << active.dump();
  EXPECT_EQ(active["not_stopped"], nlohmann::json::array({0})) << active.dump();
  EXPECT_EQ(confirmed, 200) << answer.dump();
  EXPECT_EQ(answer["source"], "dashboard-test");
  EXPECT_EQ(answer["actuator"], "all");
  EXPECT_EQ(answer["acknowledged"], true);
  EXPECT_EQ(answer["confirmed"], true);
  EXPECT_EQ(answer["stopped"], nlohmann::json::array({0})) << answer.dump();
  EXPECT_GE(answer["matched"].get<int>(), 1);
  EXPECT_EQ(got.size(), 2u + 1u + 1u) << "the four POSTs' stops";
  ASSERT_FALSE(got.empty()) << "the secured reader received no EStop";
  for (std::size_t k = 0; k < got.size(); ++k) {
    const auto& e = got[k];
    EXPECT_EQ(dds::get_string(e.source), "dashboard-test");
    EXPECT_TRUE(e.latched);
    EXPECT_EQ(e.actuator_id, hasel_ALL_ACTUATORS);
    EXPECT_EQ(dds::get_string(e.reason), k + 1 < got.size()
                                             ? "secured test"
                                             : "dashboard e-stop (request body not understood)");
  }
  ASSERT_TRUE(bad);
  EXPECT_EQ(bad->status, 200) << bad->body;
  EXPECT_NE(bad->body.find("every actuator was stopped"), std::string::npos) << bad->body;
  remove_material(dir);
}
