// DDS Security with Cyclone 0.10's built-in plugins and the material of `hasel security init`,
// and rogue participants against the real-time rig (the five loop services at 1 kHz holding the
// actuator at 4 mm).
//
// Rogues: an unauthenticated participant (no security at all); an "intruder" with a valid
// identity certificate and the signed permissions `hasel security init --identity` gives it
// (subscribe only), whose writers Cyclone refuses to create; and the same intruder acting as a
// participant that ignores its own permissions: its permissions (signed by the real
// permissions CA) grant the attack topics only in the domain id it runs under locally, while
// it talks on the rig's wire domain (ExternalDomainId), where it has no publish grant, so the
// rig's services must refuse its writers themselves. Each attack writes VoltageCommand 10 kV,
// DacCommand at full scale on partition sim, a Heartbeat "plant_simulator-0 STOPPING" and a
// latched EStop for 1 s at about 1 kHz. The same attacks against the open rig document what
// happens without security.
//
// Domain ids 80 (two secured participants), 81 (the secured rig), 82 (the open rig), 43 (the
// secured rig of the refused-participant report) on the wire; local ids 80-83, 44-45 (the
// refused participants') and 221 (the intruder's own); loopback, a tag per test and process.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <set>
#include <string>
#include <vector>

#include "hasel/dds/dds.hpp"
#include "hasel/dds/security.hpp"
#include "hasel/deploy/process.hpp"
#include "hasel/service/heartbeat.hpp"
#include "hasel/service/qos.hpp"
#include "hasel/service/runtime.hpp"
#include "rig_files.hpp"

namespace fs = std::filesystem;
using nlohmann::json;
using namespace hasel;

namespace {

const std::string kSrc = HASEL_SOURCE_DIR;
const std::string kCli = HASEL_CLI_EXE;
constexpr double kPlateau_m = 4e-3;
constexpr int kIntruderLocalDomain = 221;

int run(const std::string& cmd) { return std::system(cmd.c_str()); }

// `hasel security init DIR --identity intruder`, and DIR/rogue: the intruder's certificate
// and key with permissions that grant the attack topics in domain kIntruderLocalDomain only
// (subscribe everywhere), signed with the real permissions CA.
fs::path make_material(const std::string& name) {
  const fs::path dir =
      fs::temp_directory_path() / ("hasel_sec_" + name + "_" + std::to_string(getpid()));
  fs::remove_all(dir);
  fs::remove_all(dir.string() + "-ca");
  EXPECT_EQ(run(kCli + " security init " + dir.string() + " --identity intruder >/dev/null"), 0);
  // The CAs' private keys are not in the folder the services are given.
  for (const char* key : {"identity_ca.key", "permissions_ca.key"}) {
    EXPECT_FALSE(fs::exists(dir / key)) << key;
    EXPECT_TRUE(fs::exists(dir.string() + "-ca/" + key)) << key;
  }
  const fs::path r = dir / "rogue";
  fs::create_directories(r);
  fs::permissions(r, fs::perms::owner_all);  // an identity's folder: 0700
  fs::copy_file(dir / "intruder" / "cert.pem", r / "cert.pem");
  fs::copy_file(dir / "intruder" / "key.pem", r / "key.pem");
  fs::permissions(r / "key.pem", fs::perms::owner_read | fs::perms::owner_write);
  std::ofstream(r / "permissions.xml")
      << "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n<dds><permissions><grant name=\"rogue\">"
         "<subject_name>CN=intruder,O=hasel-rig</subject_name>"
         "<validity><not_before>2020-01-01T00:00:00</not_before><not_after>2046-01-01T00:00:00</"
         "not_after></validity>"
         "<allow_rule><domains><id>"
      << kIntruderLocalDomain
      << "</id></domains>"
         "<publish><topics><topic>hasel/*</topic></topics><partitions><partition>*</partition></"
         "partitions></publish>"
         "</allow_rule><allow_rule><domains><id_range><min>0</min><max>230</max></id_range></"
         "domains>"
         "<subscribe><topics><topic>hasel/*</topic></topics><partitions><partition>*</partition></"
         "partitions></subscribe>"
         "</allow_rule><default>DENY</default></grant></permissions></dds>\n";
  EXPECT_EQ(
      run("openssl smime -sign -in " + (r / "permissions.xml").string() + " -text -out " +
          (r / "permissions.p7s").string() + " -signer " + (dir / "permissions_ca.pem").string() +
          " -inkey " + (dir.string() + "-ca/permissions_ca.key") + " 2>/dev/null"),
      0);
  return dir;
}

dds::LoopbackOptions net(const std::string& tag, const fs::path& material,
                         const std::string& identity, std::optional<uint32_t> wire = std::nullopt) {
  dds::LoopbackOptions o;
  o.tag = tag;
  o.external_domain_id = wire;
  if (!identity.empty()) o.security = dds::security_files(material.string(), identity);
  return o;
}

int64_t now_ns() { return service::realtime_ns(); }

}  // namespace

// The material: keys 0600, folders 0700; two participants with service identities discover
// each other and exchange samples; a participant without security on the same domain and tag
// neither matches nor receives nor injects anything.
TEST(DdsSecurity, AuthenticatedPeersExchangeAndAnUnauthenticatedOneIsShutOut) {
  const fs::path dir = make_material("peers");
  struct stat st {};
  ASSERT_EQ(stat((dir / "controller" / "key.pem").c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777, 0600u);
  ASSERT_EQ(stat((dir / "controller").c_str(), &st), 0);
  EXPECT_EQ(st.st_mode & 0777, 0700u);
  const std::string tag = "sec-peers-" + std::to_string(getpid());
  auto a = dds::make_loopback_participant(80, net(tag, dir, "controller"));
  auto b = dds::make_loopback_participant(81, net(tag, dir, "amplifier_output", 80));
  // The unauthenticated writer and reader in two participants of their own (within one
  // participant they would match each other locally, whatever security does on the wire).
  auto c = dds::make_loopback_participant(82, net(tag, dir, "", 80));
  auto d = dds::make_loopback_participant(83, net(tag, dir, "", 80));
  const dds::Qos q = dds::qos_for(dds::Profile::kLockstep);
  dds::Topic<msg::VoltageCommand> ta(a), tb(b), tc(c), td(d);
  dds::DataWriter<msg::VoltageCommand> wa(a, ta, q);
  dds::DataReader<msg::VoltageCommand> rb(b, tb, q);
  dds::DataWriter<msg::VoltageCommand> wc(c, tc, q);
  dds::DataReader<msg::VoltageCommand> rc(d, td, q);
  ASSERT_TRUE(wa.wait_for_readers(1, std::chrono::seconds(30)))
      << "the secured peers did not match";
  std::vector<double> got;
  const int64_t end = service::monotonic_ns() + 3'000'000'000;
  for (int i = 0; service::monotonic_ns() < end && got.size() < 20; ++i) {
    msg::VoltageCommand v{};
    v.seq = static_cast<uint64_t>(i);
    v.v_cmd_V = 100 + i;
    wa.write(v);
    v.v_cmd_V = 9999;
    wc.write(v);
    usleep(20000);
    for (const auto& s : rb.take()) got.push_back(s.v_cmd_V);
  }
  EXPECT_GE(got.size(), 20u) << "secured samples lost";
  EXPECT_EQ(std::count(got.begin(), got.end(), 9999.0), 0)
      << "the unauthenticated writer's samples arrived";
  // The open pair may match each other; neither may match a secured endpoint.
  EXPECT_LE(wc.matched_readers(), 1u) << "the unauthenticated writer matched a secured reader";
  size_t secured_seen = 0;
  for (const auto& s : rc.take()) secured_seen += s.v_cmd_V != 9999.0 ? 1 : 0;
  EXPECT_EQ(secured_seen, 0u) << "the unauthenticated reader received secured data";
  EXPECT_EQ(wa.matched_readers(), 1u) << "the unauthenticated reader matched the secured writer";
  fs::remove_all(dir);
}

// A certificate without publish grants: Cyclone refuses the writer locally.
TEST(DdsSecurity, ValidCertificateWithoutPermissionCannotCreateWriters) {
  const fs::path dir = make_material("noperm");
  const std::string tag = "sec-noperm-" + std::to_string(getpid());
  auto p = dds::make_loopback_participant(80, net(tag, dir, "intruder"));
  dds::Topic<msg::VoltageCommand> tv(p);
  dds::Topic<msg::DacCommand> td(p);
  dds::Topic<msg::Heartbeat> th(p);
  dds::Topic<msg::EStop> te(p);
  const auto refused = [](const std::function<void()>& f) {
    try {
      f();
    } catch (const dds::Error& e) {
      return e.code() == DDS_RETCODE_NOT_ALLOWED_BY_SECURITY;
    }
    return false;
  };
  EXPECT_TRUE(refused([&] { dds::DataWriter<msg::VoltageCommand> w(p, tv); }));
  EXPECT_TRUE(refused(
      [&] { dds::DataWriter<msg::DacCommand> w(p, td, dds::topic_qos<msg::DacCommand>("sim")); }));
  EXPECT_TRUE(refused([&] { dds::DataWriter<msg::Heartbeat> w(p, th); }));
  EXPECT_TRUE(refused([&] { dds::DataWriter<msg::EStop> w(p, te); }));
  // Reading is granted.
  EXPECT_NO_THROW(dds::DataReader<msg::VoltageCommand> r(p, tv));
  fs::remove_all(dir);
}

// Per-process key isolation. Each identity's folder of `hasel security init` holds that
// identity's key and the public files only (what `hasel launch` gives a service: its own
// folder), key 0600, folder 0700, and dds::identity_folder_files takes every file from it.
// Then, where the test runs as root: the controller's folder given to another user (nobody,
// as a service account would be) and DIR made 0711; that user reads its own key but neither
// the amplifier's key nor the list of identities. (Root itself reads every key: file modes do
// not hold against root, and all processes of one user can read each other's keys.)
TEST(DdsSecurity, EachIdentityFolderHoldsOnlyItsOwnKeyAndAnotherUserCannotReadIt) {
  const fs::path dir = make_material("isolation");
  const std::set<std::string> expected = {"cert.pem",        "key.pem",
                                          "permissions.p7s", "permissions.xml",
                                          "identity_ca.pem", "permissions_ca.pem",
                                          "governance.p7s"};
  for (const auto& kind : rig_test::kLoopServices) {
    SCOPED_TRACE(kind);
    const fs::path id = dir / kind;
    std::set<std::string> names;
    for (const auto& e : fs::directory_iterator(id)) names.insert(e.path().filename().string());
    EXPECT_EQ(names, expected);
    struct stat st {};
    ASSERT_EQ(stat(id.c_str(), &st), 0);
    EXPECT_EQ(st.st_mode & 0777, 0700u);
    ASSERT_EQ(stat((id / "key.pem").c_str(), &st), 0);
    EXPECT_EQ(st.st_mode & 0777, 0600u);
    const dds::SecurityFiles f = dds::identity_folder_files(id.string(), kind);
    for (const std::string* p : {&f.identity_ca, &f.permissions_ca, &f.governance,
                                 &f.identity_certificate, &f.private_key, &f.permissions})
      EXPECT_EQ(fs::path(*p).parent_path(), id) << *p;
  }
  // A folder others may enter is refused.
  fs::permissions(dir / "controller", fs::perms::owner_all | fs::perms::group_exec);
  EXPECT_THROW(dds::identity_folder_files((dir / "controller").string(), "controller"), dds::Error);
  fs::permissions(dir / "controller", fs::perms::owner_all);
  if (geteuid() != 0 || run("command -v setpriv >/dev/null 2>&1") != 0) {
    std::cout << "  not root (or no setpriv): the other-user part is not run\n";
  } else {
    const std::string as_nobody = "setpriv --reuid=65534 --regid=65534 --clear-groups ";
    ASSERT_EQ(run("chown -R 65534:65534 " + (dir / "controller").string()), 0);
    fs::permissions(dir, fs::perms::owner_all | fs::perms::group_exec | fs::perms::others_exec);
    EXPECT_EQ(run(as_nobody + "cat " + (dir / "controller" / "key.pem").string() + " >/dev/null"),
              0)
        << "the controller's user cannot read its own key";
    EXPECT_NE(run(as_nobody + "cat " + (dir / "amplifier_output" / "key.pem").string() +
                  " >/dev/null 2>&1"),
              0)
        << "another user read the amplifier's key";
    EXPECT_NE(run(as_nobody + "ls " + dir.string() + " >/dev/null 2>&1"), 0)
        << "another user listed the identities";
    std::cout << "  as uid 65534: own key readable, amplifier_output's key and DIR's listing "
                 "refused; root (this test) reads both\n";
  }
  fs::remove_all(dir);
  fs::remove_all(dir.string() + "-ca");
}

namespace {

using Child = deploy::ChildProcess;

// The services of deploy/services/rig_realtime.json on a ramp to 4 mm and a long hold, each
// with its own identity's folder when `material` is set; the test's participant (identity operator)
// is the plant's "test_driver" and reads the truth and the amplifier status.
class Rig {
 public:
  Rig(const std::string& name, int domain, const fs::path& material)
      : domain_(domain), material_(material) {
    tag_ = name + "-" + std::to_string(getpid());
    dir_ = fs::temp_directory_path() / ("hasel_secrig_" + tag_);
    fs::create_directories(dir_);
    const std::string cfg_path =
        rig_test::write_plateau_rig(dir_, kPlateau_m, 20.0, {"test_driver"});
    pp_ = std::make_unique<dds::DomainParticipant>(dds::make_loopback_participant(
        domain, net(tag_, material, material.empty() ? "" : "operator")));
    hb_ = std::make_unique<service::HeartbeatPublisher>(*pp_, "test_driver");
    const auto rt = service::Mode::kRealtime;
    truth_t_ = std::make_unique<dds::Topic<msg::SimTruth>>(*pp_);
    truth_r_ = std::make_unique<dds::DataReader<msg::SimTruth>>(
        *pp_, *truth_t_, service::stream_qos<msg::SimTruth>(rt, "sim").keep_all());
    ast_t_ = std::make_unique<dds::Topic<msg::AmplifierStatus>>(*pp_);
    ast_r_ = std::make_unique<dds::DataReader<msg::AmplifierStatus>>(
        *pp_, *ast_t_, dds::recorder_reader_qos(dds::Profile::kStatus));
    for (const auto& kind : rig_test::kLoopServices) {
      deploy::ProcessSpec spec;
      spec.name = kind;
      spec.exe = rig_test::service_executables().at(kind);
      spec.args = {"--config", cfg_path, "--domain", std::to_string(domain), "--tag", tag_};
      // As `hasel launch` does: each service only its own identity's folder.
      if (!material.empty()) spec.env["HASEL_SECURITY_IDENTITY_DIR"] = (material / kind).string();
      spec.log_file = log(kind);
      children_[kind] = std::make_unique<Child>(spec);
    }
  }
  ~Rig() {
    children_.clear();
    std::error_code ec;
    if (!::testing::Test::HasFailure()) fs::remove_all(dir_, ec);
  }
  const std::string& tag() const { return tag_; }
  std::string log(const std::string& kind) const { return (dir_ / (kind + ".log")).string(); }
  std::string logs() const {
    return rig_test::head_of_logs(
        children_, [this](const std::string& k) { return log(k); }, 3000);
  }
  /// SIGTERM to every service, and each one's exit status (-1: did not exit in 20 s).
  std::map<std::string, int> stop_all() {
    std::map<std::string, int> rc;
    for (auto& [kind, c] : children_) c->signal(SIGTERM);
    for (auto& [kind, c] : children_) rc[kind] = c->wait(20).value_or(-1);
    return rc;
  }
  bool joined() {
    if (!truth_r_->wait_for_writers(1, std::chrono::seconds(60))) return false;
    hb_->set_state(hasel_SERVICE_RUNNING);
    return true;
  }
  void drain() {
    for (auto& s : truth_r_->take()) truth.push_back(s);
    for (auto& s : ast_r_->take()) astatus.push_back(s);
  }
  bool until(const std::function<bool()>& pred, double timeout_s) {
    return rig_test::drain_until([this] { drain(); }, pred, timeout_s);
  }
  bool on_plateau() const {
    return !truth.empty() && truth.back().v_applied_V > 1000 &&
           std::fabs(truth.back().q_m - kPlateau_m) < 0.2e-3;
  }

  std::vector<msg::SimTruth> truth;
  std::vector<msg::AmplifierStatus> astatus;

 private:
  int domain_;
  fs::path material_;
  std::string tag_;
  fs::path dir_;
  std::unique_ptr<dds::DomainParticipant> pp_;
  std::unique_ptr<service::HeartbeatPublisher> hb_;
  std::unique_ptr<dds::Topic<msg::SimTruth>> truth_t_;
  std::unique_ptr<dds::DataReader<msg::SimTruth>> truth_r_;
  std::unique_ptr<dds::Topic<msg::AmplifierStatus>> ast_t_;
  std::unique_ptr<dds::DataReader<msg::AmplifierStatus>> ast_r_;
  std::map<std::string, std::unique_ptr<Child>> children_;
};

// The four attacks from one participant for `duration_s` (`all` false: VoltageCommand only);
// returns the largest number of readers any of its writers matched.
uint32_t attack(dds::DomainParticipant& p, double duration_s, bool all = true,
                const std::function<bool()>& done = {}) {
  const auto rt = service::Mode::kRealtime;
  dds::Topic<msg::VoltageCommand> tv(p);
  dds::Topic<msg::DacCommand> td(p);
  dds::Topic<msg::Heartbeat> th(p);
  dds::Topic<msg::EStop> te(p);
  dds::DataWriter<msg::VoltageCommand> wv(p, tv,
                                          service::stream_qos<msg::VoltageCommand>(rt, "sim"));
  dds::DataWriter<msg::DacCommand> wd(p, td, service::stream_qos<msg::DacCommand>(rt, "sim"));
  dds::DataWriter<msg::Heartbeat> wh(p, th);
  dds::DataWriter<msg::EStop> we(p, te);
  uint32_t matched = 0;
  const int64_t end = service::monotonic_ns() + static_cast<int64_t>(duration_s * 1e9);
  for (uint64_t i = 0; service::monotonic_ns() < end && !(done && i % 100 == 0 && done()); ++i) {
    const int64_t t = now_ns();
    msg::VoltageCommand v{};
    v.seq = i;
    v.sample_time_ns = v.source_time_ns = t;
    v.actuator_id = 0;
    v.v_cmd_V = 10000;
    wv.write(v);
    if (!all) {
      if (i % 10 == 0) matched = std::max(matched, wv.matched_readers());
      usleep(1000);
      continue;
    }
    msg::DacCommand d{};
    d.seq = i;
    d.sample_time_ns = d.source_time_ns = t;
    d.actuator_id = 0;
    d.dac_V = 10.0;
    wd.write(d);
    if (i % 10 == 0) {
      msg::Heartbeat h{};
      h.seq = i;
      h.sample_time_ns = h.source_time_ns = t;
      dds::set_string_truncated(h.service, "plant_simulator-0");
      h.state = hasel_SERVICE_STOPPING;
      h.pid = 1;
      wh.write(h);
      msg::EStop e{};
      e.seq = i;
      e.sample_time_ns = e.source_time_ns = t;
      dds::set_string_truncated(e.source, "operator-rogue");
      e.actuator_id = hasel_ALL_ACTUATORS;
      e.latched = true;
      dds::set_string_truncated(e.reason, "rogue");
      we.write(e);
      matched = std::max({matched, wv.matched_readers(), wd.matched_readers(), wh.matched_readers(),
                          we.matched_readers()});
    }
    usleep(1000);
  }
  return matched;
}

// What one window did to the rig. The rogues' success looks like this (the open rig, measured):
// an accepted 10 kV command or full-scale DacCommand holds the output at 10 kV for the whole
// attack and drives the stroke past 10 mm; a forged EStop latches ESTOP; a forged STOPPING
// heartbeat ends the run. The loop's own transients look like this (the same rig with no rogue,
// measured under load): an amplifier watchdog trip when a service is scheduled late, the
// output ramped down, the stroke falling, then the controller's re-approach with brief peaks up
// to 10 kV. So the output is judged by how long it stays above the plateau's voltage + kHigh_V,
// against a window without any rogue in the same run.
struct Effect {
  double q_lo = 1, q_hi = -1, v_hi = 0;
  bool estop = false, truth_after = false;
  uint32_t trips = 0;  // amplifier watchdog trips in the window
  double high_ms = 0;  // time with the output above the plateau's voltage + kHigh_V
};

constexpr double kAttack_s = 1.0;
constexpr double kHigh_V = 1000;
// Bounds against the no-rogue window: an attack that gets through holds 10 kV for about
// kAttack_s (measured: 927-987 ms); the loop's own peaks stayed above the plateau + 1 kV for
// 0-24 ms, 38 ms in one run (measured, load 7-9 on 2 cores).
constexpr double kHighMargin_ms = 100;
constexpr double kOvershoot_m = 0.5e-3;  // a command that gets through: past 10 mm

// The applied voltage that holds the plateau: the median over the last 0.2 s.
double plateau_V(const Rig& rig) {
  std::vector<double> v;
  for (size_t i = rig.truth.size() > 200 ? rig.truth.size() - 200 : 0; i < rig.truth.size(); ++i)
    v.push_back(rig.truth[i].v_applied_V);
  if (v.empty()) return 0;
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

// What the rig did from `from` on (sample time) until a second after the call, with `level_V`
// the plateau's voltage: stroke range, largest applied voltage, time above level_V + kHigh_V
// (SimTruth at 1 kHz: one sample is 1 ms), an amplifier in ESTOP, watchdog trips, and whether
// the plant still published 1 s on.
Effect effect(Rig& rig, int64_t from, double level_V) {
  rig.until([] { return false; }, 1.0);
  Effect e;
  for (const auto& t : rig.truth) {
    if (t.sample_time_ns < from) continue;
    e.q_lo = std::min(e.q_lo, t.q_m);
    e.q_hi = std::max(e.q_hi, t.q_m);
    e.v_hi = std::max(e.v_hi, t.v_applied_V);
    e.high_ms += t.v_applied_V > level_V + kHigh_V ? 1.0 : 0.0;
  }
  uint32_t trips0 = 0, trips1 = 0;
  for (const auto& s : rig.astatus) {
    e.estop |= s.sample_time_ns >= from && s.state == hasel_AMPLIFIER_ESTOP;
    (s.sample_time_ns < from ? trips0 : trips1) = s.watchdog_trips;
  }
  e.trips = trips1 > trips0 ? trips1 - trips0 : 0;
  e.truth_after = !rig.truth.empty() && rig.truth.back().sample_time_ns > from + 1'000'000'000;
  return e;
}

void print(const Effect& e, double level_V, const std::string& who) {
  std::cout << "  " << who << ": stroke " << e.q_lo * 1e3 << " .. " << e.q_hi * 1e3
            << " mm, max applied " << e.v_hi << " V, " << e.high_ms << " ms above " << level_V
            << " + " << kHigh_V << " V, watchdog trips " << e.trips << ", ESTOP " << e.estop
            << ", run goes on " << e.truth_after << "\n";
}

struct Window {
  double level_V;
  Effect e;
};

// A window of kAttack_s with no rogue: what the loop itself does on the plateau.
Window baseline(Rig& rig) {
  const double level = plateau_V(rig);
  const int64_t at = now_ns();
  rig.until([] { return false; }, kAttack_s);
  const Effect e = effect(rig, at, level);
  print(e, level, "no rogue (baseline)");
  return {level, e};
}

void settle(Rig& rig) {
  ASSERT_TRUE(rig.until([&] { return rig.on_plateau(); }, 30)) << "not on the plateau\n"
                                                               << rig.logs();
  const int64_t t = now_ns() + 1'000'000'000;
  ASSERT_TRUE(rig.until([&] { return now_ns() > t && rig.on_plateau(); }, 30)) << rig.logs();
}

// The attack window against the baseline: no sustained high output, no overshoot, no ESTOP,
// the run goes on. The stroke's lowest point is printed, not asserted: the loop's own watchdog
// trips take it down in the baseline too (see the test's comment).
void expect_unaffected(const Effect& e, const Window& base, const std::string& who) {
  print(e, base.level_V, who);
  EXPECT_LE(e.high_ms, base.e.high_ms + kHighMargin_ms)
      << who << ": the output stayed high (no-rogue window: " << base.e.high_ms << " ms)";
  EXPECT_LT(e.q_hi, std::max(base.e.q_hi, kPlateau_m) + kOvershoot_m) << who << ": overshoot";
  EXPECT_FALSE(e.estop) << who << ": the forged EStop latched the amplifier";
  EXPECT_TRUE(e.truth_after) << who << ": the forged STOPPING heartbeat ended the run";
}

}  // namespace

// Secured rig: neither rogue holds the output up, overshoots the stroke, stops the run or
// latches the amplifier (each window judged against a window without rogue just before it); none
// of their writers is matched; the services log the refused writers of the certified one.
// Measured: the stroke dips in the no-rogue windows too (as low as 0 mm after a burst of watchdog
// trips at load 8 on 2 cores), so its lowest point is printed, not asserted.
TEST(DdsSecurity, RoguesDoNotAffectTheSecuredRig) {
  const fs::path dir = make_material("rig");
  {
    Rig rig("secrig", 81, dir);
    ASSERT_TRUE(rig.joined()) << rig.logs();
    settle(rig);
    if (::testing::Test::HasFatalFailure()) return;
    Window base = baseline(rig);
    int64_t at = now_ns();
    {
      auto p = dds::make_loopback_participant(82, net(rig.tag(), {}, "", 81));
      EXPECT_EQ(attack(p, kAttack_s), 0u) << "an unauthenticated writer was matched";
    }
    expect_unaffected(effect(rig, at, base.level_V), base, "unauthenticated rogue");
    settle(rig);
    if (::testing::Test::HasFatalFailure()) return;
    base = baseline(rig);
    at = now_ns();
    {
      auto p =
          dds::make_loopback_participant(kIntruderLocalDomain, net(rig.tag(), dir, "rogue", 81));
      EXPECT_EQ(attack(p, kAttack_s), 0u) << "a writer without a publish grant was matched";
      expect_unaffected(effect(rig, at, base.level_V), base, "certified rogue without permission");
      // The refused writers in the services' logs: a service logs them once it has
      // authenticated the rogue's participant, which under load may take longer than the
      // attack window, so the attack goes on (up to 20 s) until both have.
      const auto refused_in = [&](const char* kind) {
        return deploy::read_file(rig.log(kind))
                   .find("Access control does not allow remote writer") != std::string::npos;
      };
      const auto both = [&] {
        return refused_in("amplifier_output") && refused_in("plant_simulator");
      };
      EXPECT_EQ(attack(p, 20.0, true, both), 0u) << "a writer without a publish grant was matched";
      for (const char* kind : {"amplifier_output", "plant_simulator"}) {
        EXPECT_TRUE(refused_in(kind)) << kind << " did not log the refused writers\n"
                                      << deploy::read_file(rig.log(kind)).substr(0, 3000);
      }
    }
  }
  fs::remove_all(dir);
}

// `hasel rig` under DDS Security (HASEL_SECURITY_DIR=DIR in its environment): every process
// it starts gets only its own identity's folder, so each loop service runs secured and ends
// with its summary, which carries what DDS Security refused (nothing here). The run's own
// status is printed, not asserted: under load the recorder's handshakes with the services can
// take longer than the short run (then its recording lacks rows and the run fails naming them;
// docs/safety.md).
TEST(DdsSecurity, HaselRigGivesEachProcessOnlyItsOwnIdentity) {
  const fs::path dir = make_material("hasel_rig");
  // Without DIR's own copy of the permissions CA a process given all of DIR cannot start
  // secured (security_files: missing file); one given its identity's folder (which holds a copy)
  // can: each service's summary is there only if it got its own folder.
  fs::remove(dir / "permissions_ca.pem");
  const fs::path out = fs::temp_directory_path() / ("hasel_secrig_cli_" + std::to_string(getpid()));
  fs::remove_all(out);
  const std::string log = out.string() + ".log";
  const std::string cmd = "HASEL_SECURITY_DIR=" + dir.string() + " " + kCli +
                          " rig --duration 0.3 --domain 46 --tag sec-cli-" +
                          std::to_string(getpid()) + " --run-dir " + out.string() +
                          " --no-plot --timeout 120 > " + log + " 2>&1";
  const int status = run(cmd);
  std::printf("hasel rig status %d\n%s", status, deploy::read_file(log).c_str());
  for (const auto& kind : rig_test::kLoopServices) {
    const std::string l = deploy::read_file((out / "logs" / (kind + ".log")).string());
    EXPECT_NE(l.find("\"refused_participants\":0"), std::string::npos)
        << kind << " did not run secured\n"
        << l.substr(0, 3000);
  }
  fs::remove_all(out);
  fs::remove(log);
  fs::remove_all(dir);
}

// The open rig, the same attacks from an unauthenticated participant: its writers are matched.
// First VoltageCommand alone: the amplifier's own check (the pinned controller writer) rejects
// and counts them (rejected_writer) and the output is judged as in the secured rig. Then all
// four: what they do is printed (the forged EStop and STOPPING heartbeat are accepted without
// security, the full-scale DacCommand reaches the plant), and the same measure must see it.
TEST(DdsSecurity, OpenRigAcceptsTheRoguesWriters) {
  Rig rig("openrig", 82, {});
  ASSERT_TRUE(rig.joined()) << rig.logs();
  settle(rig);
  if (::testing::Test::HasFatalFailure()) return;
  const auto rejected_writer = [&] {
    uint64_t n = 0;
    for (const auto& s : rig.astatus) n = std::max<uint64_t>(n, s.rejected_writer);
    return n;
  };
  const Window base = baseline(rig);
  int64_t at = now_ns();
  const uint64_t before = rejected_writer();
  auto p = dds::make_loopback_participant(80, net(rig.tag(), {}, "", 82));
  const uint32_t matched_v = attack(p, kAttack_s, false);
  const Effect ev = effect(rig, at, base.level_V);
  std::cout << "  open rig, VoltageCommand 10 kV: matched " << matched_v
            << " reader(s), rejected as another writer's " << rejected_writer() - before << "\n";
  EXPECT_GT(matched_v, 0u) << "without security the rogue's writer should be matched";
  EXPECT_GT(rejected_writer(), before)
      << "the amplifier did not reject the rogue's VoltageCommands";
  expect_unaffected(ev, base, "open rig, VoltageCommand only (writer pinning)");
  at = now_ns();
  const uint32_t matched = attack(p, kAttack_s);
  const Effect e = effect(rig, at, base.level_V);
  std::cout << "  open rig, all four attacks: matched " << matched << " reader(s)\n";
  print(e, base.level_V, "open rig, all four attacks");
  EXPECT_GT(matched, 0u);
  // The same measure sees an attack that gets through (the full-scale DacCommand on partition
  // sim reaches the plant: no writer check there).
  EXPECT_GT(e.high_ms, base.e.high_ms + kHighMargin_ms) << "the open rig's attack went unseen";
}

namespace {

// A participant with a self-signed certificate that claims to be the controller: its own
// certificate as its identity CA, the controller's (public) permissions and the rig's
// governance, so its own Cyclone creates it; the rig's identity CA did not sign it.
dds::SecurityFiles self_signed_controller(const fs::path& material) {
  const fs::path d = material / "selfsigned";
  fs::create_directories(d);
  fs::permissions(d, fs::perms::owner_all);
  EXPECT_EQ(run("openssl ecparam -name prime256v1 -genkey -noout -out " + (d / "key.pem").string() +
                " 2>/dev/null && openssl req -x509 -new -key " + (d / "key.pem").string() +
                " -subj /O=hasel-rig/CN=controller -days 30 -out " + (d / "cert.pem").string() +
                " 2>/dev/null"),
            0);
  fs::permissions(d / "key.pem", fs::perms::owner_read | fs::perms::owner_write);
  dds::SecurityFiles f = dds::security_files(material.string(), "controller");
  f.identity_ca = f.identity_certificate = (d / "cert.pem").string();
  f.private_key = (d / "key.pem").string();
  return f;
}

}  // namespace

// Item: a refused participant leaves a trace. The secured real-time rig (wire domain 43); an
// unauthenticated participant (local id 44) and one with a self-signed "controller"
// certificate (local id 45) join for 3 s each and leave. Asserted: every service's log names
// both by GUID and by this process's pid (dds::SecurityMonitor: "refused participant ... no
// DDS Security", "participant ... not authenticated: ..."), and each service's summary
// carries "security": {"refused_participants": 2, "unauthenticated": 1, "not_authenticated":
// 1}: the rig's services and the test's own participant (operator) authenticated.
TEST(DdsSecurity, RefusedParticipantsAreNamedInEveryServicesLogAndSummary) {
  const fs::path dir = make_material("refused");
  const std::string pid = std::to_string(getpid());
  std::map<std::string, int> rc;
  {
    Rig rig("secrefused", 43, dir);
    ASSERT_TRUE(rig.joined()) << rig.logs();
    const int64_t joined = service::monotonic_ns();
    {
      auto open = dds::make_loopback_participant(44, net(rig.tag(), {}, "", 43));
      rig.until([] { return false; }, 3.0);
    }
    {
      dds::LoopbackOptions o = net(rig.tag(), {}, "", 43);
      o.security = self_signed_controller(dir);
      auto forged = dds::make_loopback_participant(45, o);
      rig.until([] { return false; }, 3.0);
    }
    // Past the monitor's authentication timeout since the forged one joined, in case its
    // departure is not seen before the services stop.
    const int64_t judged = joined + 3'000'000'000 + dds::SecurityMonitor::kAuthTimeoutNs;
    rig.until([&] { return service::monotonic_ns() > judged; }, 20.0);
    rc = rig.stop_all();
    for (const auto& kind : rig_test::kLoopServices) {
      const std::string log = deploy::read_file(rig.log(kind));
      const std::string who = ", pid " + pid + ", domain ";
      // The first line starting with `prefix` names this process and says `why`.
      const auto expect_line = [&](const std::string& prefix, const std::string& why) {
        const auto at = log.find(prefix);
        EXPECT_NE(at, std::string::npos) << kind << ":\n" << log.substr(0, 4000);
        if (at == std::string::npos) return;
        const std::string line = log.substr(at, log.find('\n', at) - at);
        std::cout << "  " << kind << ": " << line << "\n";
        EXPECT_NE(line.find(who), std::string::npos) << line;
        EXPECT_NE(line.find(why), std::string::npos) << line;
      };
      expect_line("DDS Security: refused participant ", "no DDS Security");
      expect_line("DDS Security: participant ", "not authenticated");
      // The summary line: "<instance> summary {json}".
      const auto s = log.find(" summary {");
      ASSERT_NE(s, std::string::npos) << kind << " printed no summary\n" << log.substr(0, 4000);
      const json j = json::parse(log.substr(s + 9, log.find('\n', s) - s - 9));
      ASSERT_TRUE(j.contains("security")) << kind << ": " << j.dump();
      const json& sec = j["security"];
      std::cout << "  " << kind << " summary security: " << sec.dump() << "\n";
      EXPECT_EQ(sec["refused_participants"].get<int>(), 2) << kind;
      EXPECT_EQ(sec["unauthenticated"].get<int>(), 1) << kind;
      EXPECT_EQ(sec["not_authenticated"].get<int>(), 1) << kind;
      for (const auto& line : sec["refused"]) {
        EXPECT_NE(line.get<std::string>().find(who), std::string::npos)
            << kind << " refused a participant not of this test: " << line;
      }
    }
  }
  fs::remove_all(dir);
  fs::remove_all(dir.string() + "-ca");
}
