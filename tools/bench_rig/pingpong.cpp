// bench_rig [1] and [1b]: ddsperf ping/pong, and the same ping/pong through hasel::dds.
#include "bench_rig.hpp"

namespace bench {

DdsperfResult run_ddsperf(int domain, const std::string& xml_path, double secs,
                          const std::string& dir) {
  setenv("CYCLONEDDS_URI", ("file://" + xml_path).c_str(), 1);
  const std::string d = std::to_string(domain);
  const std::string dur = std::to_string(static_cast<int>(std::ceil(secs)));
  DdsperfResult r;
  {
    Child pong(ddsperf_exe(), {"-i", d, "-D", std::to_string(static_cast<int>(secs) + 15), "pong"},
               dir + "/pong.log");
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
    Child ping(ddsperf_exe(), {"-i", d, "-D", dur, "ping"}, dir + "/ping.log");
    const auto st = ping.wait(secs + 30);
    pong.stop();
    if (!st) {
      std::printf("  ddsperf ping did not finish\n");
      return r;
    }
    if (*st != 0)
      std::printf("  ddsperf ping exit status %d (log %s/ping.log)\n", *st, dir.c_str());
  }
  unsetenv("CYCLONEDDS_URI");
  // "[pid] 2.000  host:pid size 12 mean 16.6us min 10.3us 50% 11.4us 90% 16.2us 99% 27.0us max
  // 12126.6us cnt 29501"
  const std::regex re(
      R"(size \d+ mean ([0-9.]+)us min ([0-9.]+)us 50% ([0-9.]+)us 90% ([0-9.]+)us 99% ([0-9.]+)us max ([0-9.]+)us cnt (\d+))");
  std::vector<double> p50, p99;
  std::istringstream in(slurp(dir + "/ping.log"));
  std::string line;
  int k = 0;
  while (std::getline(in, line)) {
    std::smatch m;
    if (!std::regex_search(line, m, re)) continue;
    if (k++ == 0) continue;  // first interval: warm-up
    p50.push_back(std::stod(m[3]));
    p99.push_back(std::stod(m[5]));
    r.max_us = std::isnan(r.max_us) ? std::stod(m[6]) : std::max(r.max_us, std::stod(m[6]));
    r.count += std::stol(m[7]);
  }
  if (p50.empty()) {
    std::printf("  no ddsperf latency lines in %s/ping.log\n", dir.c_str());
    return r;
  }
  r.intervals = static_cast<int>(p50.size());
  r.p50_us = stats_of(p50).p50;
  r.p99_us = stats_of(p99).p50;
  r.ok = true;
  return r;
}

// ---------------------------------------------------------------------------------------------
// The project's DDS layer alone: ping/pong of AdcFrame -> Measurement with the lockstep QoS
// (reliable, keep-all, partition "sim") and the services' wait pattern (a WaitSet with a
// ReadCondition, take(), write). Separates what hasel::dds costs from what the services do.

dds::Qos pingpong_qos(const std::string& profile) {
  dds::Qos q = dds::qos_for(dds::profile_from_name(profile).value_or(dds::Profile::kLockstep));
  q.partition("sim");
  return q;
}

// One end of the ping/pong: reads In, writes Out, on its own loopback participant.
template <class In, class Out>
struct PingPongEnd {
  PingPongEnd(int domain, const std::string& tag, const std::string& profile)
      : pp(participant(domain, tag)),
        in_t(pp),
        in(pp, in_t, pingpong_qos(profile)),
        out_t(pp),
        out(pp, out_t, pingpong_qos(profile)),
        ws(pp),
        rc(in) {}
  static dds::DomainParticipant participant(int domain, const std::string& tag) {
    dds::LoopbackOptions net;
    net.tag = tag;
    return dds::make_loopback_participant(domain, net);
  }
  dds::DomainParticipant pp;
  dds::Topic<In> in_t;
  dds::DataReader<In> in;
  dds::Topic<Out> out_t;
  dds::DataWriter<Out> out;
  dds::WaitSet ws;
  dds::ReadCondition rc;
};

int run_pong(int domain, const std::string& tag, const std::string& profile,
             const std::string& trigger) {
  PingPongEnd<msg::AdcFrame, msg::Measurement> end(domain, tag, profile);
  auto& in = end.in;
  auto& out = end.out;
  auto& ws = end.ws;
  auto& rc = end.rc;
  std::atomic<int64_t> last{service::monotonic_ns()};
  std::atomic<bool> seen{false};
  const auto answer = [&] {
    for (const auto& f : in.take()) {
      msg::Measurement m{};
      m.seq = f.seq;
      m.sample_time_ns = f.sample_time_ns;
      m.source_time_ns = f.source_time_ns;
      out.write(m);
      last = service::monotonic_ns();
      seen = true;
    }
  };
  if (trigger == "listener") {
    in.on_data_available(answer);
  } else {
    ws.attach(rc);
  }
  while (service::monotonic_ns() - last < (seen ? 3'000'000'000LL : 60'000'000'000LL)) {
    if (trigger == "listener") {
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
    } else {
      ws.wait(std::chrono::milliseconds(100));
      answer();
    }
  }
  in.remove_listener();
  return 0;
}

// trigger "waitset": the services' pattern (a thread blocked in a WaitSet takes and writes);
// "listener": take and write in the data-available listener on both sides, as ddsperf does.
PingResult run_ping(int domain, const std::string& tag, const std::string& profile,
                    const std::string& trigger, double secs, const std::string& dir) {
  PingResult r;
  Child pong("/proc/self/exe", {"--pong", std::to_string(domain), tag, profile, trigger},
             dir + "/hasel_pong_" + trigger + ".log");
  PingPongEnd<msg::Measurement, msg::AdcFrame> end_point(domain, tag, profile);
  auto& in = end_point.in;
  auto& out = end_point.out;
  auto& ws = end_point.ws;
  ws.attach(end_point.rc);
  if (!in.wait_for_writers(1, std::chrono::seconds(30))) {
    std::printf("  hasel pong did not come up (log %s/hasel_pong_%s.log)\n", dir.c_str(),
                trigger.c_str());
    return r;
  }
  while (out.matched_readers() < 1) std::this_thread::sleep_for(std::chrono::milliseconds(2));
  std::this_thread::sleep_for(std::chrono::milliseconds(300));
  std::vector<double> half_rtt;
  half_rtt.reserve(static_cast<size_t>(secs * 200000));
  const int64_t end = service::monotonic_ns() + static_cast<int64_t>(secs * 1e9);
  const auto ping = [&](uint64_t k) {
    msg::AdcFrame f{};
    f.seq = k;
    f.sample_time_ns = static_cast<int64_t>(k);
    f.source_time_ns = service::monotonic_ns();  // the send time travels with the ping
    out.write(f);
  };
  if (trigger == "listener") {
    std::mutex mu;
    std::condition_variable cv;
    bool finished = false;
    uint64_t k = 0;
    in.on_data_available([&] {
      for (const auto& m : in.take()) {
        if (m.seq != k) continue;
        const int64_t now = service::monotonic_ns();
        if (k >= 100)
          half_rtt.push_back(static_cast<double>(now - m.source_time_ns) * 1e-3 / 2);  // warm-up
        if (now >= end) {
          std::lock_guard<std::mutex> lk(mu);
          finished = true;
          cv.notify_one();
          return;
        }
        ping(++k);
      }
    });
    ping(0);
    std::unique_lock<std::mutex> lk(mu);
    if (!cv.wait_until(lk,
                       std::chrono::steady_clock::now() + std::chrono::duration<double>(secs + 5),
                       [&] { return finished; })) {
      lk.unlock();
      in.remove_listener();
      std::printf("  hasel ping (listener): no reply to %lu\n", static_cast<unsigned long>(k));
      return r;
    }
    lk.unlock();
    in.remove_listener();
  } else {
    for (uint64_t k = 0; service::monotonic_ns() < end; ++k) {
      const int64_t t0 = service::monotonic_ns();
      ping(k);
      bool got = false;
      while (!got) {
        ws.wait(std::chrono::seconds(2));
        for (const auto& m : in.take()) got = got || m.seq == k;
        if (!got && service::monotonic_ns() - t0 > 2'000'000'000LL) {
          std::printf("  hasel ping: no reply to %lu\n", static_cast<unsigned long>(k));
          return r;
        }
      }
      if (k >= 100)
        half_rtt.push_back(static_cast<double>(service::monotonic_ns() - t0) * 1e-3 /
                           2);  // warm-up
    }
  }
  pong.stop();
  r.one_way_us = stats_of(half_rtt);
  r.ok = r.one_way_us.n > 0;
  return r;
}

}  // namespace bench
