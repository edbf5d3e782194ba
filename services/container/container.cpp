#include "hasel/container/container.hpp"

#include <chrono>
#include <condition_variable>
#include <cstdlib>
#include <exception>
#include <memory>
#include <mutex>
#include <ostream>
#include <set>
#include <thread>

#include "hasel/dds/security.hpp"
#include "hasel/service/run_main.hpp"

namespace hasel::container {

namespace {

using service::UsageError;

/// "--name" of an argument "--name" or "--name=value" ("" for a value).
std::string option_name(const std::string& a) {
  if (a.size() < 3 || a.compare(0, 2, "--") != 0) return "";
  return a.substr(0, a.find('='));
}

/// `shared` without the options `own` sets, then `own`.
std::vector<std::string> merge_args(const std::vector<std::string>& shared,
                                    const std::vector<std::string>& own) {
  std::set<std::string> replaced;
  for (const auto& a : own) {
    if (const std::string n = option_name(a); !n.empty()) replaced.insert(n);
  }
  std::vector<std::string> out;
  for (std::size_t i = 0; i < shared.size(); ++i) {
    const std::string n = option_name(shared[i]);
    if (!n.empty() && replaced.count(n)) {
      const bool inline_value = shared[i].find('=') != std::string::npos;
      if (!inline_value && i + 1 < shared.size() && option_name(shared[i + 1]).empty()) ++i;
      continue;
    }
    out.push_back(shared[i]);
  }
  out.insert(out.end(), own.begin(), own.end());
  return out;
}

struct Slot {
  const ServiceEntry* entry = nullptr;
  service::Options options;
  std::unique_ptr<service::Signals> signals;
  std::thread thread;
  int status = -1;
  bool done = false;      // under the container's mutex
  bool reported = false;  // main thread only
};

}  // namespace

std::vector<Component> make_components(const std::vector<std::string>& services,
                                       const std::vector<std::string>& rest) {
  if (services.empty()) throw UsageError("container: --services: no service given");
  std::vector<Component> out;
  std::set<std::string> seen;
  for (const auto& s : services) {
    if (find_service(s) == nullptr) {
      throw UsageError("container: --services: no service \"" + s + "\" (components: " +
                       service_names() + "; the recorder runs as its own process)");
    }
    if (!seen.insert(s).second)
      throw UsageError("container: --services: \"" + s + "\" given twice");
    out.push_back({s, {}});
  }
  std::vector<std::string> shared;
  std::size_t i = 0;
  for (; i < rest.size() && rest[i] != "--for"; ++i) shared.push_back(rest[i]);
  std::vector<std::vector<std::string>> own(out.size());
  while (i < rest.size()) {  // rest[i] == "--for"
    if (i + 1 >= rest.size()) throw UsageError("container: --for: missing the service name");
    const std::string& name = rest[i + 1];
    std::size_t k = 0;
    while (k < out.size() && out[k].service != name) ++k;
    if (k == out.size()) {
      throw UsageError("container: --for " + name + ": not one of --services");
    }
    for (i += 2; i < rest.size() && rest[i] != "--for"; ++i) own[k].push_back(rest[i]);
  }
  for (std::size_t k = 0; k < out.size(); ++k) out[k].args = merge_args(shared, own[k]);
  return out;
}

int run_container(const std::vector<Component>& components, service::Signals& root,
                  const ContainerOptions& options, std::ostream& log) {
  std::vector<Slot> slots(components.size());
  std::set<std::string> kinds;
  for (std::size_t i = 0; i < components.size(); ++i) {
    slots[i].entry = find_service(components[i].service);
    if (slots[i].entry == nullptr)
      throw UsageError("container: no service \"" + components[i].service + "\"");
    const auto o =
        service::parse_args(components[i].args, slots[i].entry->name, slots[i].entry->description);
    if (!o) return 0;  // --help
    slots[i].options = *o;
    kinds.insert(slots[i].entry->name);
  }
  for (const char* var : {dds::kSecurityIdentityDirEnv, dds::kSecurityDirEnv}) {
    const char* sec = std::getenv(var);
    if (sec == nullptr || *sec == '\0' || kinds.size() <= 1) continue;
    throw UsageError(std::string("container: ") + var +
                     " is set: DDS Security (Cyclone 0.10) is configured per domain instance, so "
                     "the components of one process cannot each hold their kind's identity; run "
                     "a secured deployment's services as processes of their own");
  }

  std::mutex mu;
  std::condition_variable cv;
  std::string names;
  for (auto& s : slots) {
    s.signals = root.component();
    names += (names.empty() ? "" : ", ") + s.entry->name;
  }
  log << ("container: " + std::to_string(slots.size()) + " component(s): " + names + "\n")
      << std::flush;
  for (auto& s : slots) {
    Slot* slot = &s;
    s.thread = std::thread([slot, &mu, &cv] {
      int st = 1;
      try {
        st = service::run_main(slot->entry->name,
                               [slot] { return slot->entry->run(slot->options, *slot->signals); });
      } catch (...) {  // run_main maps every std::exception; anything else is a failure too
        st = 1;
      }
      {
        std::lock_guard<std::mutex> lk(mu);
        slot->status = st;
        slot->done = true;
      }
      cv.notify_all();
    });
  }

  std::string failed;  // the first component that failed
  int failed_status = 0;
  bool stopping = false;
  std::chrono::steady_clock::time_point stop_deadline;
  const auto begin_stop = [&] {
    stopping = true;
    stop_deadline = std::chrono::steady_clock::now() +
                    std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                        std::chrono::duration<double>(options.stop_grace_s));
  };
  std::unique_lock<std::mutex> lk(mu);
  for (;;) {
    cv.wait_for(lk, std::chrono::milliseconds(50));
    // First: a component that a signal stopped may end non-zero (the plant: an unfinished
    // run), which is not a failure. The root's flag is set before the components hear it.
    if (!stopping && root.stop_requested()) begin_stop();
    bool all_done = true;
    for (auto& s : slots) {
      all_done = all_done && s.done;
      if (!s.done || s.reported) continue;
      s.reported = true;
      log << ("container: " + s.entry->name + " ended (status " + std::to_string(s.status) + ")\n")
          << std::flush;
      if (s.status != 0 && !stopping) {
        failed = s.entry->name;
        failed_status = s.status;
        log << ("container: component " + failed + " failed (status " + std::to_string(s.status) +
                "): stopping the others\n")
            << std::flush;
        begin_stop();
        for (auto& o : slots) o.signals->request_stop();
      }
    }
    if (all_done) break;
    if (stopping && std::chrono::steady_clock::now() > stop_deadline) {
      std::string left;
      for (const auto& s : slots) {
        if (!s.done) left += (left.empty() ? "" : ", ") + s.entry->name;
      }
      log << ("container: " + left + " still running " + std::to_string(options.stop_grace_s) +
              " s (stop grace) after the stop: exiting with status 1\n")
          << std::flush;
      std::_Exit(1);  // threads that do not end cannot be joined
    }
  }
  lk.unlock();
  for (auto& s : slots) s.thread.join();
  if (!failed.empty()) {
    log << ("container: failed: component " + failed + " (status " + std::to_string(failed_status) +
            ")\n")
        << std::flush;
    return failed_status;
  }
  if (root.stop_requested() && root.last_signal() != 0) return 128 + root.last_signal();
  return 0;
}

}  // namespace hasel::container
