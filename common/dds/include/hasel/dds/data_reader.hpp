#pragma once

#include <dds/dds.h>

#include <algorithm>
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "hasel/dds/domain_participant.hpp"
#include "hasel/dds/entity.hpp"
#include "hasel/dds/error.hpp"
#include "hasel/dds/qos.hpp"
#include "hasel/dds/topic.hpp"

namespace hasel::dds {

enum class InstanceState { kAlive, kDisposed, kNoWriters };

// The parts of dds_sample_info_t that services use.
struct SampleInfo {
  bool valid_data = false;  // false: instance-state notification, only key fields are set
  bool not_read_before = true;
  InstanceState instance_state = InstanceState::kAlive;
  int64_t source_timestamp_ns = 0;  // writer's clock (dds_write_ts or wall clock)
  dds_instance_handle_t instance_handle = 0;
  dds_instance_handle_t publication_handle = 0;  // identifies the writer
};

template <typename T>
struct Sample {
  T data;
  SampleInfo info;
};

template <typename T>
class DataReader : public Entity {
 public:
  // Samples copied per Cyclone call: bounded so that a loan of large samples (RunConfig is
  // 64 KiB) stays around 1 MiB; take() loops, so this does not limit how much it returns.
  static constexpr size_t kBatch = std::clamp<size_t>((size_t{1} << 20) / sizeof(T), 1, 256);
  static constexpr size_t kAll = std::numeric_limits<size_t>::max();

  DataReader(const DomainParticipant& participant, const Topic<T>& topic,
             const Qos& qos = qos_for(TopicTraits<T>::profile))
      : Entity(create(participant.handle(), topic, qos), &participant), name_(topic.name()) {}

  DataReader(const Subscriber& subscriber, const Topic<T>& topic,
             const Qos& qos = qos_for(TopicTraits<T>::profile))
      : Entity(create(subscriber.handle(), topic, qos), &subscriber), name_(topic.name()) {}

  DataReader(DataReader&&) noexcept = default;
  DataReader& operator=(DataReader&&) noexcept = default;
  ~DataReader() { remove_listener(); }

  // The data-available listener (ISO C++ DDS: DataReaderListener::on_data_available).
  // `on_data` runs on the Cyclone thread that delivers the sample (the receive thread for a
  // remote writer) as soon as it is in the cache: no other thread has to be woken, which on
  // this host halves a ping/pong's one-way latency (bench_rig [1b]: waitset 40 us, listener
  // about ddsperf's 16 us). Rules of a listener: do not block for long, do not create or
  // delete entities, and do not throw (it is called from C: an escaping exception ends the
  // process). Writing and taking are fine. Replaces an earlier listener.
  void on_data_available(std::function<void()> on_data) {
    remove_listener();
    if (!on_data) return;
    auto fn = std::make_unique<std::function<void()>>(std::move(on_data));
    dds_listener_t* l = dds_create_listener(fn.get());
    dds_lset_data_available(l, &DataReader::data_available_trampoline);
    const dds_return_t rc = dds_set_listener(handle(), l);
    dds_delete_listener(l);
    check(rc, "dds_set_listener", name_);
    listener_fn_ = std::move(fn);
  }
  // Removes the listener. Cyclone's dds_set_listener returns only once no call of the old
  // listener is running, so the function can be destroyed after it.
  void remove_listener() noexcept {
    if (!listener_fn_) return;
    if (ancestors_alive() && handle() > 0) (void)dds_set_listener(handle(), nullptr);
    listener_fn_.reset();
  }

  // Removes up to max_samples samples from the reader cache and returns those carrying data
  // (instance-state notifications are consumed and dropped).
  std::vector<T> take(size_t max_samples = kAll) { return data_only(take_with_info(max_samples)); }

  // Like take() but leaves the samples in the cache (marked read). Each call returns the
  // cache content again, so it returns at most min(max_samples, kBatch) samples.
  std::vector<T> read(size_t max_samples = kBatch) {
    return data_only(read_with_info(max_samples));
  }

  // All samples, including invalid ones (dispose / no-writers notifications).
  std::vector<Sample<T>> take_with_info(size_t max_samples = kAll) {
    std::vector<Sample<T>> out;
    while (out.size() < max_samples) {
      const size_t n = std::min(kBatch, max_samples - out.size());
      if (fetch(true, n, out) < n) break;  // cache drained
    }
    return out;
  }

  std::vector<Sample<T>> read_with_info(size_t max_samples = kBatch) {
    std::vector<Sample<T>> out;
    fetch(false, std::min(max_samples, kBatch), out);
    return out;
  }

  uint32_t matched_writers() const {
    dds_subscription_matched_status_t st{};
    check(dds_get_subscription_matched_status(handle(), &st), "dds_get_subscription_matched_status",
          name_);
    return st.current_count;
  }

  bool wait_for_writers(uint32_t count, Duration timeout) const {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    while (matched_writers() < count) {
      if (std::chrono::steady_clock::now() >= deadline) return false;
      std::this_thread::sleep_for(std::chrono::milliseconds(2));
    }
    return true;
  }

  // The USER_DATA of a matched writer (SampleInfo::publication_handle); nullopt when that
  // writer is not (or no longer) matched, "" when it has none.
  std::optional<std::string> matched_publication_user_data(
      dds_instance_handle_t publication) const {
    dds_builtintopic_endpoint_t* ep = dds_get_matched_publication_data(handle(), publication);
    if (ep == nullptr) return std::nullopt;
    std::string out;
    void* value = nullptr;
    size_t size = 0;
    if (ep->qos && dds_qget_userdata(ep->qos, &value, &size) && value) {
      out.assign(static_cast<const char*>(value), size);
      dds_free(value);
    }
    dds_builtintopic_free_endpoint(ep);
    return out;
  }

  const std::string& topic_name() const noexcept { return name_; }

 private:
  static dds_entity_t create(dds_entity_t parent, const Topic<T>& topic, const Qos& qos) {
    return check(dds_create_reader(parent, topic.handle(), qos.to_c().get(), nullptr),
                 "dds_create_reader", topic.name());
  }

  static std::vector<T> data_only(std::vector<Sample<T>>&& samples) {
    std::vector<T> out;
    out.reserve(samples.size());
    for (auto& s : samples) {
      if (s.info.valid_data) out.push_back(s.data);
    }
    return out;
  }

  // One Cyclone read/take of up to n samples on loan, copied into `out`; returns the count.
  size_t fetch(bool take, size_t n, std::vector<Sample<T>>& out) {
    if (n == 0) return 0;
    // buf[0] == nullptr asks Cyclone for a loan. Cyclone 0.10 keeps one loan per reader, sized
    // to the largest count ever asked of it, and fills (and on return refills) that many
    // pointers: a call asking for fewer samples than an earlier one would overrun an n-sized
    // buf. Every call asks for at most kBatch, so kBatch pointers always suffice.
    // The pointer and info arrays are this thread's, allocated once per sample type: a take
    // that finds one sample or none (most of them, at 1 kHz) used to allocate and zero
    // kBatch pointers and n infos (16 KiB), 12 % of a composed lockstep loop's CPU. No user
    // code runs inside fetch, so a thread never needs two of them at once.
    thread_local std::vector<void*> buf(kBatch);
    thread_local std::vector<dds_sample_info_t> infos(kBatch);
    buf[0] = nullptr;
    const auto max = static_cast<uint32_t>(n);
    const dds_return_t got = take ? dds_take(handle(), buf.data(), infos.data(), n, max)
                                  : dds_read(handle(), buf.data(), infos.data(), n, max);
    check(got, take ? "dds_take" : "dds_read", name_);
    struct LoanGuard {
      dds_entity_t reader;
      void** buf;
      int32_t n;
      ~LoanGuard() {
        if (n > 0) (void)dds_return_loan(reader, buf, n);
      }
    } guard{handle(), buf.data(), got};
    out.reserve(out.size() + static_cast<size_t>(got));
    for (int32_t i = 0; i < got; ++i) {
      Sample<T> s;
      s.data = *static_cast<const T*>(buf[static_cast<size_t>(i)]);
      const dds_sample_info_t& in = infos[static_cast<size_t>(i)];
      s.info.valid_data = in.valid_data;
      s.info.not_read_before = in.sample_state == DDS_SST_NOT_READ;
      s.info.instance_state = in.instance_state == DDS_IST_ALIVE ? InstanceState::kAlive
                              : in.instance_state == DDS_IST_NOT_ALIVE_DISPOSED
                                  ? InstanceState::kDisposed
                                  : InstanceState::kNoWriters;
      s.info.source_timestamp_ns = in.source_timestamp;
      s.info.instance_handle = in.instance_handle;
      s.info.publication_handle = in.publication_handle;
      out.push_back(s);
    }
    return static_cast<size_t>(got);
  }

  static void data_available_trampoline(dds_entity_t, void* arg) noexcept {
    (*static_cast<std::function<void()>*>(arg))();
  }

  std::string name_;
  std::unique_ptr<std::function<void()>> listener_fn_;  // stable address: the listener's arg
};

}  // namespace hasel::dds
