#include "hasel/service/signals.hpp"

#include <pthread.h>
#include <signal.h>

namespace hasel::service {

namespace {
sigset_t handled_set() {
  sigset_t s;
  sigemptyset(&s);
  sigaddset(&s, SIGINT);
  sigaddset(&s, SIGTERM);
  sigaddset(&s, SIGUSR1);
  return s;
}
}  // namespace

Signals& Signals::install() {
  static Signals* s = [] {
    sigset_t set = handled_set();
    pthread_sigmask(SIG_BLOCK, &set, nullptr);
    return new Signals();  // lives until exit: the sigwait thread is detached at exit
  }();
  return *s;
}

Signals::Signals() {
  thread_ = std::thread([this] { run(); });
  thread_.detach();
}

Signals::~Signals() = default;

void Signals::run() {
  sigset_t set = handled_set();
  for (;;) {
    int sig = 0;
    if (sigwait(&set, &sig) != 0) continue;
    last_ = sig;
    if (sig == SIGUSR1) {
      usr1_ = true;
    } else {
      stop_ = true;
    }
    std::lock_guard<std::mutex> lk(mu_);
    if (wake_) {
      try {
        wake_->trigger();
      } catch (...) {
      }
    }
  }
}

void Signals::attach(dds::GuardCondition* wake) {
  std::lock_guard<std::mutex> lk(mu_);
  wake_ = wake;
}

void Signals::detach() {
  std::lock_guard<std::mutex> lk(mu_);
  wake_ = nullptr;
}

void Signals::request_stop() {
  stop_ = true;
  std::lock_guard<std::mutex> lk(mu_);
  if (wake_) wake_->trigger();
}

}  // namespace hasel::service
