#include "hasel/service/signals.hpp"

#include <pthread.h>
#include <signal.h>

#include <algorithm>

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

Signals::Signals(ComponentTag, Signals* parent) : parent_(parent) {}

Signals::~Signals() {
  if (parent_ == nullptr) return;
  std::lock_guard<std::mutex> lk(parent_->mu_);
  auto& v = parent_->components_;
  v.erase(std::remove(v.begin(), v.end(), this), v.end());
}

std::unique_ptr<Signals> Signals::component() {
  std::unique_ptr<Signals> c(new Signals(ComponentTag{}, this));
  std::lock_guard<std::mutex> lk(mu_);
  // A stop that came before the component existed stops it too.
  if (stop_) {
    c->stop_ = true;
    c->last_ = last_.load();
  }
  components_.push_back(c.get());
  return c;
}

void Signals::run() {
  sigset_t set = handled_set();
  for (;;) {
    int sig = 0;
    if (sigwait(&set, &sig) != 0) continue;
    deliver(sig);
  }
}

void Signals::deliver(int sig) {
  std::lock_guard<std::mutex> lk(mu_);
  if (sig == SIGUSR1) {
    usr1_ = true;
  } else {
    last_ = sig;
    stop_ = true;
  }
  trigger_locked();
  for (Signals* c : components_) c->deliver(sig);
}

void Signals::trigger_locked() {
  if (!wake_) return;
  try {
    wake_->trigger();
  } catch (...) {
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
  std::lock_guard<std::mutex> lk(mu_);
  stop_ = true;
  trigger_locked();
  for (Signals* c : components_) c->request_stop();
}

}  // namespace hasel::service
