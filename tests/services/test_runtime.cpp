#include <gtest/gtest.h>
#include <sched.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <future>
#include <set>
#include <sstream>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

#include "hasel/service/args.hpp"
#include "hasel/service/realtime.hpp"
#include "hasel/service/runtime.hpp"

using namespace hasel::service;

namespace {
std::string write_tmp(const std::string& name, const std::string& text) {
  const std::string p = ::testing::TempDir() + "/" + name;
  std::ofstream(p) << text;
  return p;
}
}  // namespace

TEST(ServiceConfig, ErrorsNameFileAndKey) {
  const auto p = write_tmp("svc_bad.json",
                           R"({"period_s": "fast", "amplifier_output": {"watchdog_periods": 0}})");
  Options o;
  o.config_path = p;
  try {
    load_common(o, "amplifier_output");
    FAIL() << "no error";
  } catch (const ConfigError& e) {
    EXPECT_EQ(e.file(), p);
    EXPECT_EQ(e.key(), "period_s");
    EXPECT_NE(std::string(e.what()).find("expected a number"), std::string::npos);
  }
  const Config c = Config::load(p);
  try {
    c.section("amplifier_output").integer("watchdog_periods", 3, 1, 100);
    FAIL();
  } catch (const ConfigError& e) {
    EXPECT_EQ(e.key(), "amplifier_output.watchdog_periods");
  }
  EXPECT_THROW(c.section("amplifier_output").allow_only({"gain_V_per_V"}), ConfigError);
}

TEST(ServiceConfig, MissingFileAndBadJson) {
  Options o;
  o.config_path = "/nonexistent/x.json";
  EXPECT_THROW(load_common(o, "controller"), ConfigError);
  o.config_path = write_tmp("svc_broken.json", "{ nope");
  EXPECT_THROW(load_common(o, "controller"), ConfigError);
}

TEST(ServiceConfig, CommandLineOverridesFile) {
  Options o;
  o.config_path =
      write_tmp("svc_ok.json", R"({"domain_id": 3, "mode": "realtime", "actuator_id": 2})");
  o.domain = 7;
  o.mode = Mode::kLockstep;
  const Common c = load_common(o, "controller");
  EXPECT_EQ(c.domain, 7);
  EXPECT_EQ(c.mode, Mode::kLockstep);
  EXPECT_EQ(c.instance, "controller-2");
  EXPECT_EQ(c.period_ns, 1000000);
}

// --wait-for holds the plant's clock; any other service refuses it (it would do nothing).
TEST(ServiceArgs, WaitForIsThePlantsOptionOnly) {
  const std::vector<std::string> args = {"--config", "c.json", "--wait-for", "recorder"};
  const auto plant = parse_args(args, "plant_simulator", "test");
  ASSERT_TRUE(plant.has_value());
  EXPECT_EQ(plant->wait_for, (std::vector<std::string>{"recorder"}));
  try {
    (void)parse_args(args, "controller", "test");
    FAIL() << "--wait-for accepted by the controller";
  } catch (const UsageError& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("controller"), std::string::npos) << m;
    EXPECT_NE(m.find("--wait-for"), std::string::npos) << m;
  }
}

TEST(LatencyStats, PercentilesAndMisses) {
  LatencyStats s;
  for (int i = 1; i <= 1000; ++i) s.add(i * 1000, 990000);
  EXPECT_EQ(s.count(), 1000u);
  EXPECT_EQ(s.deadline_misses(), 10u);
  EXPECT_NEAR(s.p50(), 500000, 2000);
  EXPECT_NEAR(s.p99(), 990000, 2000);
  EXPECT_EQ(s.max(), 1000000);
}

TEST(LatencyStats, HistogramPercentilesMatchOrderStatistics) {
  // Log-normal-ish latencies over six decades: every percentile within 0.2 % of the exact
  // order statistic, and the run length does not matter (no window).
  LatencyStats s;
  std::vector<int64_t> v;
  uint64_t x = 12345;
  for (int i = 0; i < 200000; ++i) {
    x = x * 6364136223846793005ULL + 1442695040888963407ULL;
    const double u = static_cast<double>(x >> 11) / 9007199254740992.0;
    const auto lat = static_cast<int64_t>(std::pow(10.0, 1.0 + 6.0 * u));
    v.push_back(lat);
    s.add(lat);
  }
  std::sort(v.begin(), v.end());
  for (double p : {0.0, 0.01, 0.5, 0.9, 0.99, 0.999, 1.0}) {
    const auto exact = v[static_cast<size_t>(p * static_cast<double>(v.size() - 1))];
    EXPECT_NEAR(static_cast<double>(s.percentile(p)), static_cast<double>(exact),
                std::max(1.0, 0.002 * static_cast<double>(exact)))
        << "p = " << p;
  }
  EXPECT_EQ(s.max(), v.back());
  s.add(-5);  // clock skew: counted as 0, not a crash
  EXPECT_EQ(s.percentile(0.0), 0);
}

TEST(PeriodicSchedule, CountsLateTicks) {
  PeriodicSchedule p(1000);
  LatencyStats s;
  p.start(0);
  p.tick(10, &s);    // on time
  p.tick(3500, &s);  // 2.5 periods late
  EXPECT_EQ(s.deadline_misses(), 1u);
  EXPECT_EQ(p.next_deadline(), 2000);  // one period per tick (no catch-up burst below 20 periods)
}

namespace {
// The options of a Shell test on its own domain id and tag (services suite: 221-222).
Options shell_options(const std::string& name, int domain) {
  Options o;
  o.config_path = write_tmp(name + ".json", "{\"domain_id\": " + std::to_string(domain) + "}");
  o.tag = name + "-" + std::to_string(::getpid());
  return o;
}

// A Shell with a Reference reader (lockstep QoS) and a writer on a second participant of the
// same domain and tag, matched.
struct ShellWithReader {
  ShellWithReader(const Options& o, Signals& sig)
      : c(load_common(o, "controller")),
        sh(c, sig),
        topic(sh.participant()),
        reader(sh.participant(), topic, qos()),
        pub(hasel::dds::make_loopback_participant(c.domain, net(*o.tag))),
        pub_topic(pub),
        writer(pub, pub_topic, qos()) {}
  static hasel::dds::Qos qos() { return stream_qos<hasel::msg::Reference>(Mode::kLockstep, "sim"); }
  static hasel::dds::LoopbackOptions net(const std::string& tag) {
    hasel::dds::LoopbackOptions n;
    n.tag = tag;
    return n;
  }
  void write(uint64_t seq) {
    hasel::msg::Reference r{};
    r.seq = seq;
    writer.write(r);
  }
  const Common c;
  Shell sh;
  hasel::dds::Topic<hasel::msg::Reference> topic;
  hasel::dds::DataReader<hasel::msg::Reference> reader;
  hasel::dds::DomainParticipant pub;
  hasel::dds::Topic<hasel::msg::Reference> pub_topic;
  hasel::dds::DataWriter<hasel::msg::Reference> writer;
};
}  // namespace

// Shell::listen + dispatch: the step runs for every sample without the main thread waiting,
// the main thread's own step call under lock() sees the same state, an exception thrown by the
// step in a listener comes out of the next wait(), and after it the listeners are off. Domain
// 221 (services suite), its own tag.
TEST(ShellDispatch, StepRunsInListenersAndItsErrorsComeOutOfWait) {
  Signals& sig = Signals::install();
  const Options o = shell_options("shell-dispatch", 221);
  ASSERT_TRUE(load_common(o, "controller").listener_dispatch);  // the default in lockstep
  {
    Options rt = o;
    rt.mode = Mode::kRealtime;
    EXPECT_FALSE(
        load_common(rt, "controller").listener_dispatch);  // auto: the WaitSet in real time
  }
  ShellWithReader t(o, sig);
  Shell& sh = t.sh;
  auto& reader = t.reader;
  ASSERT_TRUE(t.writer.wait_for_readers(1, std::chrono::seconds(10)));
  std::vector<uint64_t> seen;
  const auto write = [&](uint64_t seq) { t.write(seq); };
  write(0);  // before dispatch: dispatch() runs the step once for it
  sh.listen(reader);
  auto dispatch = sh.dispatch([&] {
    for (const auto& r : reader.take()) {
      if (r.seq == 99) throw std::runtime_error("step failed at seq 99");
      seen.push_back(r.seq);
    }
  });
  for (uint64_t k = 1; k <= 20; ++k) write(k);
  const auto deadline = monotonic_ns() + 10'000'000'000LL;
  // The writer shares this process's Cyclone instance, which delivers in write() itself: the
  // listener runs on this thread here (between processes, on the receive thread).
  for (;;) {
    {
      auto lk = sh.lock();
      if (seen.size() == 21) break;
    }
    ASSERT_LT(monotonic_ns(), deadline) << "the listener did not take every sample";
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
  }
  for (uint64_t k = 0; k <= 20; ++k) EXPECT_EQ(seen[k], k);
  write(99);
  bool thrown = false;
  for (int i = 0; i < 100 && !thrown; ++i) {
    try {
      sh.wait(std::chrono::milliseconds(100));
    } catch (const std::runtime_error& e) {
      thrown = true;
      EXPECT_STREQ(e.what(), "step failed at seq 99");
    }
  }
  EXPECT_TRUE(thrown) << "the listener's exception did not reach wait()";
  write(100);  // the listeners are off: it stays in the cache
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  {
    auto lk = sh.lock();
    EXPECT_EQ(seen.size(), 21u);
  }
  const auto left = reader.take();
  ASSERT_EQ(left.size(), 1u);
  EXPECT_EQ(left[0].seq, 100u);
}

// A listener never blocks on the step's mutex: one that finds the step busy leaves it pending and
// whoever holds the mutex runs it before letting go. (1) Re-entered on the step's own thread (the
// step's write is delivered in this process at once, as inside a container): the step runs again
// on that thread before the outer write returns, no deadlock. (2) While the main thread holds
// lock(), a write from another thread returns without waiting for it, and the step runs when the
// lock is let go, on the main thread. Domain 221, its own tag.
TEST(ShellDispatch, AListenerThatFindsTheStepBusyLeavesItPendingAndNeverBlocks) {
  Signals& sig = Signals::install();
  ShellWithReader t(shell_options("shell-dispatch-pending", 221), sig);
  Shell& sh = t.sh;
  auto& reader = t.reader;
  ASSERT_TRUE(t.writer.wait_for_readers(1, std::chrono::seconds(10)));
  // The write from inside the step goes to a second topic and reader: Cyclone holds a writer's
  // lock while it delivers and runs one listener call per reader at a time, so a step in a
  // listener must not write on the writer whose delivery it is in, nor reach the reader whose
  // listener it is in (no service does: each hop of the loop writes another topic).
  using hasel::msg::Measurement;
  const auto mqos = stream_qos<Measurement>(Mode::kLockstep, "sim");
  hasel::dds::Topic<Measurement> m_topic(sh.participant()), m_pub_topic(t.pub);
  hasel::dds::DataReader<Measurement> m_reader(sh.participant(), m_topic, mqos);
  hasel::dds::DataWriter<Measurement> m_writer(t.pub, m_pub_topic, mqos);
  ASSERT_TRUE(m_writer.wait_for_readers(1, std::chrono::seconds(10)));
  std::vector<std::pair<uint64_t, std::thread::id>> seen;
  int steps = 0;
  sh.listen(reader);
  sh.listen(m_reader);
  auto dispatch = sh.dispatch([&] {
    ++steps;
    // m_reader first: the sample written below arrives after this take, so only a second
    // run of the step can take it.
    for (const auto& m : m_reader.take()) seen.emplace_back(m.seq, std::this_thread::get_id());
    for (const auto& r : reader.take()) {
      seen.emplace_back(r.seq, std::this_thread::get_id());
      if (r.seq == 1) {
        Measurement m{};
        m.seq = 2;
        m_writer.write(m);  // delivered inside this write, into the busy step
      }
    }
  });
  const auto main_id = std::this_thread::get_id();
  const int steps_before = steps;
  t.write(1);
  {
    auto lk = sh.lock();
    ASSERT_EQ(seen.size(), 2u) << "the re-entered sample was not taken before write() returned";
    EXPECT_EQ(seen[0].first, 1u);
    EXPECT_EQ(seen[1].first, 2u);
    EXPECT_EQ(seen[1].second, main_id);
    EXPECT_EQ(steps - steps_before, 2) << "one step for sample 1, the pending one for sample 2";
  }
  std::promise<void> written;
  auto done = written.get_future();
  std::thread other;
  {
    auto lk = sh.lock();
    other = std::thread([&] {
      t.write(3);
      written.set_value();
    });
    EXPECT_EQ(done.wait_for(std::chrono::seconds(5)), std::future_status::ready)
        << "a write from another thread waited for the held lock";
    EXPECT_EQ(seen.size(), 2u) << "the step ran while lock() was held";
  }
  other.join();  // (a listener that had blocked goes on once the lock is let go)
  ASSERT_EQ(seen.size(), 3u) << "the step left pending did not run when lock() was let go";
  EXPECT_EQ(seen[2].first, 3u);
  EXPECT_EQ(seen[2].second, main_id);
}

TEST(ShellDispatch, BadDispatchKeyNamesFileAndKey) {
  Options o;
  o.config_path = write_tmp("shell_dispatch_bad.json", R"({"dispatch": "polling"})");
  try {
    load_common(o, "controller");
    FAIL() << "no error for dispatch = polling";
  } catch (const std::exception& e) {
    const std::string m = e.what();
    EXPECT_NE(m.find("shell_dispatch_bad.json"), std::string::npos) << m;
    EXPECT_NE(m.find("dispatch"), std::string::npos) << m;
  }
}

// A step that throws on dispatch()'s first call: the exception comes out of dispatch() and no
// listener is left behind to run on the caller's unwound state. Domain 222.
TEST(ShellDispatch, AFirstStepThatThrowsLeavesNoListener) {
  Signals& sig = Signals::install();
  ShellWithReader t(shell_options("shell-dispatch-throw", 222), sig);
  Shell& sh = t.sh;
  auto& reader = t.reader;
  ASSERT_TRUE(t.writer.wait_for_readers(1, std::chrono::seconds(10)));
  t.write(0);
  sh.listen(reader);
  int calls = 0;
  EXPECT_THROW(
      {
        auto d = sh.dispatch([&] {
          ++calls;
          throw std::runtime_error("first step failed");
        });
      },
      std::runtime_error);
  EXPECT_EQ(calls, 1);
  t.write(1);  // same process: a listener still installed would run in this write
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  EXPECT_EQ(calls, 1);
  EXPECT_EQ(reader.take().size(), 2u);  // both samples are still in the cache
}

TEST(RunConfigJson, FitsOrSaysWhyNot) {
  const nlohmann::json cfg = {{"controller", {{"kp", 2.5}}}, {"tag", "t1"}};
  EXPECT_EQ(hasel::service::run_config_json(cfg, 1000), cfg.dump());
  const std::string note = hasel::service::run_config_json(cfg, 10);
  EXPECT_LE(note.size(), 200u);
  const auto j = nlohmann::json::parse(note);  // still JSON, not a cut-off text
  EXPECT_EQ(j.at("bytes").get<std::size_t>(), cfg.dump().size());
  EXPECT_NE(j.at("error").get<std::string>().find("exceeds"), std::string::npos);
}

// The real-time options (hasel/service/realtime.hpp): what the process may not do is a warning
// naming the option, and the option is dropped; a malformed environment value is an error.
TEST(Realtime, RefusedOptionWarnsAndFallsBack) {
  hasel::deploy::RealtimeOptions w;
  w.cpus = {1023};  // no such CPU here
  std::ostringstream log;
  const auto in = hasel::service::apply_realtime(w, "controller-0", log);
  EXPECT_TRUE(in.cpus.empty());
  EXPECT_NE(log.str().find("controller-0: realtime: warning: CPU affinity 1023 refused"),
            std::string::npos)
      << log.str();
  EXPECT_NE(log.str().find("running on any CPU"), std::string::npos) << log.str();
}

// keep_cpus_awake: one SCHED_IDLE thread pinned to each CPU the process may run on, in a child
// process (the spinners live as long as their process).
TEST(Realtime, KeepCpusAwakeStartsOneIdleSpinnerPerCpu) {
  const long cpus = static_cast<long>(hasel::deploy::allowed_cpus().size());
  ASSERT_GT(cpus, 0);
  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    hasel::deploy::RealtimeOptions w;
    w.keep_cpus_awake = true;
    std::ostringstream log;
    if (!hasel::service::apply_realtime(w, "plant_simulator-0", log).keep_cpus_awake) _exit(100);
    if (log.str().find("plant_simulator-0: realtime: CPUs ") == std::string::npos) _exit(101);
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    // The SCHED_IDLE threads, each pinned to one CPU, each CPU once.
    std::set<int> pinned;
    int idle = 0;
    for (const auto& e : std::filesystem::directory_iterator("/proc/self/task")) {
      const pid_t tid = static_cast<pid_t>(std::stol(e.path().filename().string()));
      if (sched_getscheduler(tid) != SCHED_IDLE) continue;
      ++idle;
      cpu_set_t set;
      if (sched_getaffinity(tid, sizeof set, &set) != 0 || CPU_COUNT(&set) != 1) _exit(102);
      for (int c = 0; c < CPU_SETSIZE; ++c)
        if (CPU_ISSET(c, &set)) pinned.insert(c);
    }
    _exit(idle == static_cast<int>(pinned.size()) ? idle : 103);
  }
  int status = 0;
  ASSERT_EQ(waitpid(child, &status, 0), child);
  ASSERT_TRUE(WIFEXITED(status));
  EXPECT_EQ(WEXITSTATUS(status), cpus) << "100: refused, 101: not logged, 102: not pinned to "
                                          "one CPU, 103: two spinners on one CPU";
}

TEST(Realtime, EnvironmentValueParsedOrNamed) {
  ::setenv(hasel::deploy::kRealtimeEnv, R"({"policy": "rr", "priority": 5})", 1);
  const auto rt = hasel::service::realtime_from_env();
  EXPECT_EQ(rt.policy, hasel::deploy::SchedPolicy::kRr);
  EXPECT_EQ(rt.priority, 5);
  ::setenv(hasel::deploy::kRealtimeEnv, R"({"policy": "edf"})", 1);
  try {
    (void)hasel::service::realtime_from_env();
    ADD_FAILURE() << "accepted";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("HASEL_REALTIME: key 'realtime.policy'"),
              std::string::npos)
        << e.what();
  }
  ::unsetenv(hasel::deploy::kRealtimeEnv);
  EXPECT_FALSE(hasel::service::realtime_from_env().any());
}

// Signals::component() (hasel container): a component's stop stops only it; its parent's stop
// reaches every component; a component made after the stop starts stopped. Each component's
// GuardCondition is triggered. The parent here is itself a component of the process's
// Signals (the process's own stop would last for the rest of this test program). No DDS
// traffic: the guard conditions live on a participant of domain 222.
TEST(SignalsComponent, OwnStopAndTheParentsStop) {
  Signals& root = Signals::install();
  auto parent = root.component();
  auto a = parent->component();
  auto b = parent->component();
  EXPECT_TRUE(a->is_component());
  EXPECT_FALSE(root.is_component());
  hasel::dds::LoopbackOptions net;
  net.tag = "signals-component-" + std::to_string(getpid());
  hasel::dds::DomainParticipant pp = hasel::dds::make_loopback_participant(222, net);
  hasel::dds::GuardCondition ga(pp), gb(pp);
  a->attach(&ga);
  b->attach(&gb);
  a->request_stop();
  EXPECT_TRUE(a->stop_requested());
  EXPECT_TRUE(ga.triggered());
  EXPECT_EQ(a->last_signal(), 0);
  EXPECT_FALSE(b->stop_requested());
  EXPECT_FALSE(gb.triggered());
  EXPECT_FALSE(parent->stop_requested());
  parent->request_stop();
  EXPECT_TRUE(b->stop_requested());
  EXPECT_TRUE(gb.triggered());
  EXPECT_TRUE(parent->component()->stop_requested());
  EXPECT_FALSE(root.stop_requested());
  a->detach();
  b->detach();
}
