#include "libs/transport/cyclonedds/cyclonedds_bus.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <deque>
#include <exception>
#include <map>
#include <cstdio>
#include <mutex>
#include <optional>
#include <shared_mutex>
#include <string>
#include <thread>
#include <unordered_map>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "dds/dds.h"
#include "libs/core/logging.h"
#include "libs/core/status.h"
#include "libs/transport/cyclonedds/cyclonedds_domain.h"
#include "libs/transport/cyclonedds/cyclonedds_security.h"
#include "libs/transport/dds_security.h"
#include "libs/transport/cyclonedds/cyclonedds_wire.h"

namespace cosafe::transport {
namespace {

using cyclonedds::DomainConfig;
using cyclonedds::DomainLease;
using cyclonedds::WireOps;
using cyclonedds::WireOpsFor;
using Clock = std::chrono::steady_clock;

// Samples taken from a DDS reader per dds_take call.
constexpr size_t kTakeBatch = 32;

// A deadline that may be infinite (std::condition_variable cannot wait
// until time_point::max() portably).
struct Deadline {
  bool infinite = false;
  Clock::time_point at{};

  static Deadline After(absl::Duration d) {
    if (d >= absl::Hours(24 * 365)) return {true, {}};
    if (d < absl::ZeroDuration()) d = absl::ZeroDuration();
    return {false, Clock::now() + absl::ToChronoNanoseconds(d)};
  }
};

template <typename Pred>
bool WaitUntil(std::condition_variable& cv, std::unique_lock<std::mutex>& lock,
               const Deadline& deadline, Pred pred) {
  if (deadline.infinite) {
    cv.wait(lock, pred);
    return true;
  }
  return cv.wait_until(lock, deadline.at, pred);
}

absl::Status DdsError(dds_return_t rc, absl::string_view what) {
  const std::string message = absl::StrCat("cyclonedds: ", what, ": ", dds_strretcode(rc));
  switch (rc) {
    case DDS_RETCODE_BAD_PARAMETER:
    case DDS_RETCODE_INCONSISTENT_POLICY:
      return absl::InvalidArgumentError(message);
    case DDS_RETCODE_OUT_OF_RESOURCES:
      return absl::ResourceExhaustedError(message);
    case DDS_RETCODE_PRECONDITION_NOT_MET:
    case DDS_RETCODE_ALREADY_DELETED:
      return absl::FailedPreconditionError(message);
    case DDS_RETCODE_TIMEOUT:
      return absl::DeadlineExceededError(message);
    case DDS_RETCODE_NOT_ALLOWED_BY_SECURITY:
      return absl::PermissionDeniedError(message);
    default:
      return absl::InternalError(message);
  }
}

// Owns one DDS entity (deleted with the owner).
class Entity {
 public:
  Entity() = default;
  explicit Entity(dds_entity_t e) : e_(e) {}
  ~Entity() { Reset(); }
  Entity(Entity&& o) noexcept : e_(std::exchange(o.e_, 0)) {}
  Entity& operator=(Entity&& o) noexcept {
    if (this != &o) {
      Reset();
      e_ = std::exchange(o.e_, 0);
    }
    return *this;
  }
  Entity(const Entity&) = delete;
  Entity& operator=(const Entity&) = delete;

  dds_entity_t get() const { return e_; }
  void Reset() {
    if (e_ > 0) {
      const dds_return_t rc = dds_delete(e_);
      if (rc < 0) COSAFE_LOG_WARN("transport(cyclonedds): dds_delete: {}", dds_strretcode(rc));
    }
    e_ = 0;
  }

 private:
  dds_entity_t e_ = 0;
};

struct QosDeleter {
  void operator()(dds_qos_t* q) const { dds_delete_qos(q); }
};
using QosPtr = std::unique_ptr<dds_qos_t, QosDeleter>;

struct ListenerDeleter {
  void operator()(dds_listener_t* l) const { dds_delete_listener(l); }
};
using ListenerPtr = std::unique_ptr<dds_listener_t, ListenerDeleter>;

dds_duration_t ToDdsDuration(absl::Duration d) {
  if (d >= absl::Hours(24 * 365)) return DDS_INFINITY;
  return absl::ToInt64Nanoseconds(d);
}

bool KeepLast(const QosProfile& q) { return q.history == HistoryKind::kKeepLast; }
bool TransientLocal(const QosProfile& q) { return q.durability == Durability::kTransientLocal; }
bool Reliable(const QosProfile& q) { return q.reliability == Reliability::kReliable; }

void SetCommonQos(dds_qos_t* qos, const QosProfile& q) {
  dds_qset_reliability(qos, Reliable(q) ? DDS_RELIABILITY_RELIABLE : DDS_RELIABILITY_BEST_EFFORT,
                       ToDdsDuration(q.max_blocking_time));
  dds_qset_durability(qos,
                      TransientLocal(q) ? DDS_DURABILITY_TRANSIENT_LOCAL : DDS_DURABILITY_VOLATILE);
}

QosPtr WriterQos(const QosProfile& q) {
  QosPtr qos(dds_create_qos());
  SetCommonQos(qos.get(), q);
  if (KeepLast(q)) {
    dds_qset_history(qos.get(), DDS_HISTORY_KEEP_LAST, q.depth);
  } else if (TransientLocal(q)) {
    dds_qset_history(qos.get(), DDS_HISTORY_KEEP_LAST, q.max_queue);
  } else {
    dds_qset_history(qos.get(), DDS_HISTORY_KEEP_ALL, DDS_LENGTH_UNLIMITED);
  }
  dds_data_representation_id_t xcdr1[] = {DDS_DATA_REPRESENTATION_XCDR1};
  dds_qset_data_representation(qos.get(), 1, xcdr1);
  return qos;
}

// A reliable keep-all subscriber back-pressures writers through the DDS
// reader's resource limits: of its max_queue samples, ReaderLimit wait in
// the DDS reader and the rest in the subscriber's queue. Every other DDS
// reader is unlimited and drained on arrival (cyclonedds_bus.h).
bool BackPressures(const QosProfile& q) { return Reliable(q) && !KeepLast(q); }
int ReaderLimit(const QosProfile& q) { return std::max(1, q.max_queue / 2); }
size_t QueueCapacity(const QosProfile& q) {
  return static_cast<size_t>(BackPressures(q) ? q.max_queue - ReaderLimit(q) : q.max_queue);
}

QosPtr ReaderQos(const QosProfile& q) {
  QosPtr qos(dds_create_qos());
  SetCommonQos(qos.get(), q);
  dds_qset_history(qos.get(), DDS_HISTORY_KEEP_ALL, DDS_LENGTH_UNLIMITED);
  if (BackPressures(q)) {
    dds_qset_resource_limits(qos.get(), ReaderLimit(q), DDS_LENGTH_UNLIMITED, ReaderLimit(q));
  } else {
    dds_qset_resource_limits(qos.get(), DDS_LENGTH_UNLIMITED, DDS_LENGTH_UNLIMITED,
                             DDS_LENGTH_UNLIMITED);
  }
  return qos;
}

// Logs at most 10 occurrences, then every 1000th.
bool ShouldLog(std::atomic<uint64_t>& counter) {
  const uint64_t n = counter.fetch_add(1, std::memory_order_relaxed) + 1;
  return n <= 10 || n % 1000 == 0;
}

struct Entry {
  std::shared_ptr<void> sample;
  std::string key;  // instance key (keep-last queues only)
};

// FIFO of samples with per-instance counts (keep-last history).
class KeyedQueue {
 public:
  explicit KeyedQueue(bool track_keys) : track_keys_(track_keys) {}

  size_t size() const { return q_.size(); }
  bool empty() const { return q_.empty(); }

  size_t CountOf(const std::string& key) const {
    auto it = counts_.find(key);
    return it == counts_.end() ? 0 : it->second;
  }
  void Push(Entry e) {
    if (track_keys_) ++counts_[e.key];
    q_.push_back(std::move(e));
  }
  Entry PopFront() {
    Entry e = std::move(q_.front());
    q_.pop_front();
    Uncount(e.key);
    return e;
  }
  void EvictOldestOf(const std::string& key) {
    for (auto it = q_.begin(); it != q_.end(); ++it) {
      if (it->key == key) {
        Uncount(key);
        q_.erase(it);
        return;
      }
    }
  }
  std::deque<Entry> Release() {
    counts_.clear();
    return std::exchange(q_, {});
  }

 private:
  void Uncount(const std::string& key) {
    if (!track_keys_) return;
    auto it = counts_.find(key);
    if (it != counts_.end() && --it->second == 0) counts_.erase(it);
  }

  bool track_keys_;
  std::deque<Entry> q_;
  std::unordered_map<std::string, size_t> counts_;
};

// One subscriber: the DDS reader, the subscriber's queue and, for the
// callback style, its delivery thread. Lock order: pump_mu_, then mu_.
class SubscriberState {
 public:
  SubscriberState(ReaderSpec spec, const WireOps& ops)
      : spec_(std::move(spec)),
        ops_(ops),
        queue_capacity_(QueueCapacity(spec_.topic.qos)),
        queue_(KeepLast(spec_.topic.qos)) {}
  ~SubscriberState() { DeleteReader(); }

  static void OnDataAvailable(dds_entity_t reader, void* arg) {
    static_cast<SubscriberState*>(arg)->Pump(reader, /*for_consumer=*/false);
  }
  static void OnRequestedIncompatibleQos(dds_entity_t /*reader*/,
                                         const dds_requested_incompatible_qos_status_t status,
                                         void* arg) {
    const auto* self = static_cast<SubscriberState*>(arg);
    COSAFE_LOG_WARN(
        "transport(cyclonedds): topic '{}': subscriber QoS {} does not match a publisher "
        "(DDS QoS policy id {}); nothing is delivered between them",
        self->spec_.topic.name, QosToString(self->spec_.topic.qos), status.last_policy_id);
  }

  void Attach(dds_entity_t reader) {
    std::lock_guard<std::mutex> lock(pump_mu_);
    reader_ = reader;
  }

  int matched_publishers() {
    std::lock_guard<std::mutex> lock(pump_mu_);
    if (reader_ <= 0) return 0;
    dds_subscription_matched_status_t status;
    if (dds_get_subscription_matched_status(reader_, &status) < 0) return 0;
    return static_cast<int>(status.current_count);
  }

  // Moves samples from the DDS reader into the queue (all of them, or as
  // many as fit for a back-pressuring subscriber; `for_consumer`: a
  // consumer waits on an empty queue, so one more may move); after
  // Shutdown() it empties the DDS reader instead. `reader` is the
  // listener's handle, 0 = the attached one. Never throws.
  void Pump(dds_entity_t reader, bool for_consumer) {
    try {
      PumpLocked(reader, for_consumer);
    } catch (const std::exception& e) {
      COSAFE_LOG_ERROR("transport(cyclonedds): topic '{}': receiving failed: {}", spec_.topic.name,
                       e.what());
      ClearBacklog();
    } catch (...) {
      COSAFE_LOG_ERROR("transport(cyclonedds): topic '{}': receiving failed", spec_.topic.name);
      ClearBacklog();
    }
  }

  std::shared_ptr<void> Take(absl::Duration timeout) {
    if (spec_.callback) return nullptr;
    const Deadline deadline = Deadline::After(timeout);
    for (;;) {
      std::shared_ptr<void> out;
      bool refill = false;
      {
        std::unique_lock<std::mutex> lock(mu_);
        auto ready = [&] { return closed_ || !queue_.empty() || backlog_; };
        if (timeout > absl::ZeroDuration() && !ready()) {
          WaitUntil(not_empty_, lock, deadline, ready);
        }
        if (closed_) return nullptr;
        if (queue_.empty()) {
          if (!backlog_) return nullptr;
        } else {
          out = queue_.PopFront().sample;
          delivered_.fetch_add(1, std::memory_order_relaxed);
        }
        refill = backlog_;
      }
      if (refill) Pump(0, /*for_consumer=*/out == nullptr);
      if (out != nullptr) return out;
    }
  }

  std::vector<std::shared_ptr<void>> TakeAll(size_t max_samples) {
    std::vector<std::shared_ptr<void>> out;
    if (spec_.callback) return out;
    // Later rounds collect what was moved from a back-pressuring DDS reader.
    for (int round = 0; round < 3 && out.size() < max_samples; ++round) {
      bool refill = false;
      {
        std::lock_guard<std::mutex> lock(mu_);
        if (closed_) return out;
        const size_t before = out.size();
        while (!queue_.empty() && out.size() < max_samples) {
          out.push_back(queue_.PopFront().sample);
        }
        delivered_.fetch_add(out.size() - before, std::memory_order_relaxed);
        refill = backlog_;
      }
      if (!refill) break;
      Pump(0, /*for_consumer=*/true);
    }
    return out;
  }

  SubscriberStats stats() const {
    SubscriberStats s;
    s.received = received_.load(std::memory_order_relaxed);
    s.delivered = delivered_.load(std::memory_order_relaxed);
    s.dropped = dropped_.load(std::memory_order_relaxed);
    s.rejected = rejected_.load(std::memory_order_relaxed);
    s.filtered = filtered_.load(std::memory_order_relaxed);
    s.callback_errors = callback_errors_.load(std::memory_order_relaxed);
    return s;
  }

  void StartDelivery(std::shared_ptr<SubscriberState> self) {
    std::lock_guard<std::mutex> lock(thread_mu_);
    thread_ = std::thread([self = std::move(self)] { self->DeliveryLoop(); });
  }

  // Closes the queue (discarding queued samples, waking readers) and
  // empties the DDS reader, so writers blocked on it resume. Idempotent.
  void Shutdown() {
    std::deque<Entry> discarded;  // destroyed outside the lock
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (!closed_) {
        closed_ = true;
        discarded = queue_.Release();
      }
    }
    not_empty_.notify_all();
    Pump(0, /*for_consumer=*/false);
  }

  // Waits for the delivery thread (a running callback finishes); from the
  // delivery thread itself the thread is detached instead.
  void Join() {
    std::lock_guard<std::mutex> lock(thread_mu_);
    if (!thread_.joinable()) return;
    if (thread_.get_id() == std::this_thread::get_id()) {
      thread_.detach();
    } else {
      thread_.join();
    }
  }

  // Deletes the DDS reader (Cyclone waits for a listener call in progress).
  void DeleteReader() {
    dds_entity_t reader = 0;
    {
      std::lock_guard<std::mutex> lock(pump_mu_);
      reader = std::exchange(reader_, 0);
    }
    if (reader > 0) {
      const dds_return_t rc = dds_delete(reader);
      if (rc < 0) {
        COSAFE_LOG_WARN("transport(cyclonedds): topic '{}': deleting the reader: {}",
                        spec_.topic.name, dds_strretcode(rc));
      }
    }
  }

 private:
  enum class Outcome { kAccepted, kRejected, kFiltered };
  struct Incoming {
    Outcome outcome;
    Entry entry;
  };

  const QosProfile& qos() const { return spec_.topic.qos; }

  void PumpLocked(dds_entity_t listener_reader, bool for_consumer) {
    std::lock_guard<std::mutex> pump_lock(pump_mu_);
    const dds_entity_t reader = listener_reader > 0 ? listener_reader : reader_;
    if (reader <= 0) {
      ClearBacklog();
      return;
    }
    const bool back_pressures = BackPressures(qos());
    for (;;) {
      size_t room = kTakeBatch;
      bool discard = false;
      {
        std::unique_lock<std::mutex> lock(mu_);
        discard = closed_;
        if (!discard && back_pressures) {
          const size_t size = queue_.size();
          room = size < queue_capacity_ ? queue_capacity_ - size : 0;
          if (room == 0 && for_consumer && size == 0) room = 1;
          room = std::min(room, kTakeBatch);
          if (room == 0) {
            backlog_ = true;
            lock.unlock();
            not_empty_.notify_all();  // a consumer of an empty queue (capacity 0) pulls
            return;
          }
        }
      }
      void* buf[kTakeBatch] = {};
      dds_sample_info_t info[kTakeBatch];
      const dds_return_t n = dds_take(reader, buf, info, room, static_cast<uint32_t>(room));
      if (n <= 0) {
        ClearBacklog();
        return;
      }
      std::vector<Incoming> incoming;
      if (!discard) {
        incoming.reserve(static_cast<size_t>(n));
        for (int32_t i = 0; i < n; ++i) {
          if (info[i].valid_data) incoming.push_back(Convert(buf[i]));
        }
      }
      dds_return_loan(reader, buf, n);
      if (!incoming.empty()) Deliver(incoming);
      if (static_cast<size_t>(n) < room) {
        ClearBacklog();
        return;
      }
      for_consumer = false;
    }
  }

  // The DDS reader was found empty (or unusable): consumers stop pulling.
  void ClearBacklog() {
    std::lock_guard<std::mutex> lock(mu_);
    backlog_ = false;
  }

  Incoming Convert(const void* wire) {
    auto sample = ops_.read(wire);
    absl::Status status =
        sample.ok() ? ValidateSample(spec_.topic.type, sample->get()) : sample.status();
    if (!status.ok()) {
      if (ShouldLog(rejected_logged_)) {
        COSAFE_LOG_WARN("transport(cyclonedds): topic '{}': invalid sample rejected: {}",
                        spec_.topic.name, std::string(status.message()));
      }
      return {Outcome::kRejected, {}};
    }
    if (!spec_.options.Accepts(spec_.topic.type, sample->get())) {
      return {Outcome::kFiltered, {}};
    }
    std::string key = KeepLast(qos()) ? InstanceKeyOf(spec_.topic.type, sample->get()) : "";
    return {Outcome::kAccepted, {*std::move(sample), std::move(key)}};
  }

  // Queues accepted samples with the QoS rules of qos.h; statistics change
  // together with the queue (a reader that sees `received` see the queue).
  void Deliver(std::vector<Incoming>& incoming) {
    const QosProfile& q = qos();
    const auto max_queue = static_cast<size_t>(q.max_queue);
    std::vector<Entry> evicted;  // destroyed outside the lock
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (closed_) return;
      for (Incoming& in : incoming) {
        if (in.outcome == Outcome::kRejected) {
          rejected_.fetch_add(1, std::memory_order_relaxed);
        } else if (in.outcome == Outcome::kFiltered) {
          filtered_.fetch_add(1, std::memory_order_relaxed);
        } else if (KeepLast(q)) {
          if (queue_.CountOf(in.entry.key) >= static_cast<size_t>(q.depth)) {
            queue_.EvictOldestOf(in.entry.key);
            dropped_.fetch_add(1, std::memory_order_relaxed);
          }
          if (queue_.size() >= max_queue) {
            evicted.push_back(queue_.PopFront());
            dropped_.fetch_add(1, std::memory_order_relaxed);
          }
          queue_.Push(std::move(in.entry));
        } else if (!BackPressures(q) && queue_.size() >= max_queue) {
          dropped_.fetch_add(1,
                             std::memory_order_relaxed);  // best-effort keep-all: drop the new one
        } else {  // back-pressuring: Pump took only what fits
          queue_.Push(std::move(in.entry));
        }
        received_.fetch_add(1, std::memory_order_relaxed);
      }
    }
    not_empty_.notify_all();
  }

  void DeliveryLoop() {
    for (;;) {
      std::shared_ptr<void> sample;
      bool refill = false;
      {
        std::unique_lock<std::mutex> lock(mu_);
        not_empty_.wait(lock, [&] { return closed_ || !queue_.empty() || backlog_; });
        if (closed_) return;
        if (!queue_.empty()) {
          sample = queue_.PopFront().sample;
          delivered_.fetch_add(1, std::memory_order_relaxed);
        }
        refill = backlog_;
      }
      if (refill) Pump(0, /*for_consumer=*/sample == nullptr);
      if (sample == nullptr) continue;
      try {
        spec_.callback(sample.get());
      } catch (const std::exception& e) {
        ReportCallbackError(e.what());
      } catch (...) {
        ReportCallbackError("non-standard exception");
      }
    }
  }

  void ReportCallbackError(const char* what) {
    const uint64_t n = callback_errors_.fetch_add(1, std::memory_order_relaxed) + 1;
    if (n <= 10 || n % 1000 == 0) {
      COSAFE_LOG_ERROR("transport(cyclonedds): topic '{}': callback threw ({} so far): {}",
                       spec_.topic.name, n, what);
    }
  }

  const ReaderSpec spec_;
  const WireOps& ops_;
  const size_t queue_capacity_;  // QueueCapacity(qos)

  std::mutex pump_mu_;  // serialises Pump; guards reader_
  dds_entity_t reader_ = 0;

  std::mutex mu_;
  std::condition_variable not_empty_;
  KeyedQueue queue_;      // guarded by mu_
  bool closed_ = false;   // guarded by mu_
  bool backlog_ = false;  // guarded by mu_: samples wait in the DDS reader

  std::atomic<uint64_t> received_{0};
  std::atomic<uint64_t> delivered_{0};
  std::atomic<uint64_t> dropped_{0};
  std::atomic<uint64_t> rejected_{0};
  std::atomic<uint64_t> filtered_{0};
  std::atomic<uint64_t> callback_errors_{0};
  std::atomic<uint64_t> rejected_logged_{0};

  std::mutex thread_mu_;
  std::thread thread_;
};

class PublisherState {
 public:
  PublisherState(TopicSpec spec, const WireOps& ops) : spec_(std::move(spec)), ops_(ops) {}
  ~PublisherState() { DeleteWriter(); }

  static void OnOfferedIncompatibleQos(dds_entity_t /*writer*/,
                                       const dds_offered_incompatible_qos_status_t status,
                                       void* arg) {
    const auto* self = static_cast<PublisherState*>(arg);
    COSAFE_LOG_WARN(
        "transport(cyclonedds): topic '{}': publisher QoS {} does not match a subscriber "
        "(DDS QoS policy id {}); nothing is delivered between them",
        self->spec_.name, QosToString(self->spec_.qos), status.last_policy_id);
  }

  void Attach(dds_entity_t writer) {
    std::unique_lock<std::shared_mutex> lock(entity_mu_);
    writer_ = writer;
  }

  absl::Status Publish(const std::shared_ptr<void>& sample) {
    if (closed_.load(std::memory_order_acquire))
      return Cancelled("publisher is closed (bus stopped)");
    if (sample == nullptr) return absl::InvalidArgumentError("Publish: null sample");
    std::shared_lock<std::shared_mutex> lock(entity_mu_);
    if (writer_ <= 0) return Cancelled("publisher is closed (bus stopped)");
    absl::StatusOr<dds_return_t> rc = ops_.write(writer_, sample.get());
    if (!rc.ok()) return rc.status();
    if (closed_.load(std::memory_order_acquire)) return Cancelled("bus stopped while publishing");
    if (*rc == DDS_RETCODE_OK) {
      published_.fetch_add(1, std::memory_order_relaxed);
      return absl::OkStatus();
    }
    if (*rc == DDS_RETCODE_TIMEOUT) {
      timeouts_.fetch_add(1, std::memory_order_relaxed);
      return absl::DeadlineExceededError(
          absl::StrCat("topic '", spec_.name, "': a reliable subscriber stayed full for ",
                       absl::FormatDuration(spec_.qos.max_blocking_time)));
    }
    return DdsError(*rc, absl::StrCat("dds_write on topic '", spec_.name, "'"));
  }

  PublisherStats stats() const {
    PublisherStats s;
    s.published = published_.load(std::memory_order_relaxed);
    s.timeouts = timeouts_.load(std::memory_order_relaxed);
    s.cancelled = cancelled_.load(std::memory_order_relaxed);
    return s;
  }

  int matched_subscribers() const {
    if (closed_.load(std::memory_order_acquire)) return 0;
    std::shared_lock<std::shared_mutex> lock(entity_mu_);
    if (writer_ <= 0) return 0;
    dds_publication_matched_status_t status;
    if (dds_get_publication_matched_status(writer_, &status) < 0) return 0;
    return static_cast<int>(status.current_count);
  }

  // Later Publish calls return Cancelled. Idempotent.
  void Shutdown() { closed_.store(true, std::memory_order_release); }

  // Deletes the DDS writer once no Publish is using it.
  void DeleteWriter() {
    std::unique_lock<std::shared_mutex> lock(entity_mu_);
    if (writer_ > 0) {
      const dds_return_t rc = dds_delete(writer_);
      if (rc < 0) {
        COSAFE_LOG_WARN("transport(cyclonedds): topic '{}': deleting the writer: {}", spec_.name,
                        dds_strretcode(rc));
      }
    }
    writer_ = 0;
  }

 private:
  absl::Status Cancelled(absl::string_view why) {
    cancelled_.fetch_add(1, std::memory_order_relaxed);
    return absl::CancelledError(absl::StrCat("topic '", spec_.name, "': ", why));
  }

  const TopicSpec spec_;
  const WireOps& ops_;
  std::atomic<bool> closed_{false};
  mutable std::shared_mutex entity_mu_;  // shared: Publish; exclusive: delete
  dds_entity_t writer_ = 0;              // guarded by entity_mu_
  std::atomic<uint64_t> published_{0};
  std::atomic<uint64_t> timeouts_{0};
  std::atomic<uint64_t> cancelled_{0};
};

class CyclonePublisher final : public ErasedPublisher {
 public:
  explicit CyclonePublisher(std::shared_ptr<PublisherState> state) : state_(std::move(state)) {}
  ~CyclonePublisher() override {
    state_->Shutdown();
    state_->DeleteWriter();
  }
  absl::Status Publish(std::shared_ptr<void> sample) override { return state_->Publish(sample); }
  PublisherStats stats() const override { return state_->stats(); }
  int matched_subscribers() const override { return state_->matched_subscribers(); }

 private:
  std::shared_ptr<PublisherState> state_;
};

class CycloneSubscriber final : public ErasedSubscriber {
 public:
  explicit CycloneSubscriber(std::shared_ptr<SubscriberState> state) : state_(std::move(state)) {}
  ~CycloneSubscriber() override {
    state_->Shutdown();
    state_->Join();
    state_->DeleteReader();
  }
  std::shared_ptr<void> Take(absl::Duration timeout) override { return state_->Take(timeout); }
  std::vector<std::shared_ptr<void>> TakeAll(size_t max_samples) override {
    return state_->TakeAll(max_samples);
  }
  SubscriberStats stats() const override { return state_->stats(); }
  int matched_publishers() const override { return state_->matched_publishers(); }

 private:
  std::shared_ptr<SubscriberState> state_;
};

class CycloneBus final : public Bus {
 public:
  CycloneBus(BusOptions options, std::unique_ptr<DomainLease> domain, Entity participant)
      : options_(std::move(options)),
        domain_(std::move(domain)),
        participant_(std::move(participant)) {}
  ~CycloneBus() override { Stop(); }

  absl::string_view backend_name() const override { return "cyclonedds"; }

  void Stop() override {
    std::lock_guard<std::mutex> stop_lock(stop_mu_);
    std::vector<std::weak_ptr<PublisherState>> weak_pubs;
    std::vector<std::weak_ptr<SubscriberState>> weak_subs;
    {
      std::lock_guard<std::mutex> lock(mu_);
      stopped_ = true;
      weak_pubs.swap(pubs_);
      weak_subs.swap(subs_);
    }
    std::vector<std::shared_ptr<PublisherState>> pubs;
    std::vector<std::shared_ptr<SubscriberState>> subs;
    for (auto& w : weak_pubs) {
      if (auto p = w.lock()) pubs.push_back(std::move(p));
    }
    for (auto& w : weak_subs) {
      if (auto s = w.lock()) subs.push_back(std::move(s));
    }
    // Close everything first (emptying the DDS readers releases writers
    // blocked on them, also inside callbacks), then wait for callbacks,
    // then delete the entities.
    for (auto& p : pubs) p->Shutdown();
    for (auto& s : subs) s->Shutdown();
    for (auto& s : subs) s->Join();
    for (auto& s : subs) s->DeleteReader();
    for (auto& p : pubs) p->DeleteWriter();
    std::map<std::string, Entity> topics;
    {
      std::lock_guard<std::mutex> lock(mu_);
      topics.swap(topics_);
    }
    topics.clear();
    if (participant_.get() > 0) {
      COSAFE_LOG_DEBUG("transport(cyclonedds): bus '{}' on domain {} stopped",
                       options_.participant_name, options_.domain_id);
    }
    participant_.Reset();
    domain_.reset();
  }

  absl::StatusOr<std::unique_ptr<ErasedPublisher>> CreateErasedPublisher(
      const TopicSpec& spec) override {
    std::lock_guard<std::mutex> lock(mu_);
    if (stopped_) return absl::FailedPreconditionError("cyclonedds bus is stopped");
    COSAFE_ASSIGN_OR_RETURN(dds_entity_t topic, TopicLocked(spec.name, spec.type));
    auto state = std::make_shared<PublisherState>(spec, WireOpsFor(spec.type));
    ListenerPtr listener(dds_create_listener(state.get()));
    dds_lset_offered_incompatible_qos(listener.get(), &PublisherState::OnOfferedIncompatibleQos);
    QosPtr qos = WriterQos(spec.qos);
    const dds_entity_t writer =
        dds_create_writer(participant_.get(), topic, qos.get(), listener.get());
    if (writer < 0) {
      return DdsError(writer, absl::StrCat("creating a writer on topic '", spec.name, "' with ",
                                           QosToString(spec.qos), SecurityContext(writer)));
    }
    state->Attach(writer);
    Prune(pubs_);
    pubs_.push_back(state);
    return std::make_unique<CyclonePublisher>(std::move(state));
  }

  absl::StatusOr<std::unique_ptr<ErasedSubscriber>> CreateErasedSubscriber(
      const ReaderSpec& spec) override {
    std::lock_guard<std::mutex> lock(mu_);
    if (stopped_) return absl::FailedPreconditionError("cyclonedds bus is stopped");
    COSAFE_ASSIGN_OR_RETURN(dds_entity_t topic, TopicLocked(spec.topic.name, spec.topic.type));
    auto state = std::make_shared<SubscriberState>(spec, WireOpsFor(spec.topic.type));
    ListenerPtr listener(dds_create_listener(state.get()));
    dds_lset_data_available(listener.get(), &SubscriberState::OnDataAvailable);
    dds_lset_requested_incompatible_qos(listener.get(),
                                        &SubscriberState::OnRequestedIncompatibleQos);
    QosPtr qos = ReaderQos(spec.topic.qos);
    const dds_entity_t reader =
        dds_create_reader(participant_.get(), topic, qos.get(), listener.get());
    if (reader < 0) {
      return DdsError(reader, absl::StrCat("creating a reader on topic '", spec.topic.name,
                                           "' with ", QosToString(spec.topic.qos),
                                           SecurityContext(reader)));
    }
    state->Attach(reader);
    // Transient-local history may have arrived before the handle was ours.
    state->Pump(0, /*for_consumer=*/false);
    if (spec.callback) state->StartDelivery(state);
    Prune(subs_);
    subs_.push_back(state);
    return std::make_unique<CycloneSubscriber>(std::move(state));
  }

 private:
  template <typename T>
  static void Prune(std::vector<std::weak_ptr<T>>& v) {
    v.erase(std::remove_if(v.begin(), v.end(), [](const auto& w) { return w.expired(); }), v.end());
  }

  // For an endpoint refused by the access-control plugin: whose permissions.
  std::string SecurityContext(dds_return_t rc) const {
    if (rc != DDS_RETCODE_NOT_ALLOWED_BY_SECURITY) return "";
    return absl::StrCat(" (DDS Security role '", options_.security_role, "', permissions in '",
                        options_.security_dir, "': the Access-Permissions plugin has no grant)");
  }

  absl::StatusOr<dds_entity_t> TopicLocked(const std::string& name, MessageType type) {
    COSAFE_RETURN_IF_ERROR(domain_->ClaimTopic(name, type));
    auto it = topics_.find(name);
    if (it != topics_.end()) return it->second.get();
    const dds_entity_t topic = dds_create_topic(participant_.get(), WireOpsFor(type).descriptor,
                                                name.c_str(), nullptr, nullptr);
    if (topic < 0) {
      return DdsError(topic,
                      absl::StrCat("creating topic '", name, "' (", MessageTypeName(type), ")"));
    }
    topics_.emplace(name, Entity(topic));
    return topic;
  }

  const BusOptions options_;
  std::unique_ptr<DomainLease> domain_;
  Entity participant_;
  std::mutex stop_mu_;  // serialises Stop()
  std::mutex mu_;
  bool stopped_ = false;                              // guarded by mu_
  std::map<std::string, Entity> topics_;              // guarded by mu_
  std::vector<std::weak_ptr<PublisherState>> pubs_;   // guarded by mu_
  std::vector<std::weak_ptr<SubscriberState>> subs_;  // guarded by mu_
};

// Cyclone's log lines while a secured participant is created (the plugins
// say there why they refuse the credentials); still printed on stderr.
struct SecurityLogCapture {
  static constexpr size_t kMaxText = 2000;
  std::mutex mu;
  std::string text;  // guarded by mu

  static void Sink(void* arg, const dds_log_data_t* data) {
    std::string line(data->message, data->size);
    while (!line.empty() && (line.back() == '\n' || line.back() == ' ')) line.pop_back();
    std::fprintf(stderr, "cyclonedds: %s\n", line.c_str());
    auto* self = static_cast<SecurityLogCapture*>(arg);
    std::lock_guard<std::mutex> lock(self->mu);
    if (line.empty() || self->text.size() >= kMaxText) return;
    if (!self->text.empty()) self->text += "; ";
    self->text += line;
  }
};

}  // namespace

absl::StatusOr<std::unique_ptr<Bus>> CreateCycloneDdsBus(const BusOptions& options) {
  COSAFE_ASSIGN_OR_RETURN(DomainConfig config, cyclonedds::ResolveDomainConfig(options));
  COSAFE_ASSIGN_OR_RETURN(std::optional<DdsSecurityFiles> security, ResolveDdsSecurity(options));
  if (security.has_value()) {
    COSAFE_RETURN_IF_ERROR(cyclonedds::CheckNoConfigSecurity(config.xml, config.source));
  }
  COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<DomainLease> domain,
                          DomainLease::Acquire(options.domain_id, config));
  QosPtr qos(dds_create_qos());
  if (!options.participant_name.empty()) {
    dds_qset_entity_name(qos.get(), options.participant_name.c_str());
  }
  if (security.has_value()) {
    COSAFE_RETURN_IF_ERROR(cyclonedds::AddSecurityProperties(*security, qos.get()));
  }
  SecurityLogCapture capture;
  if (security.has_value()) dds_set_log_sink(&SecurityLogCapture::Sink, &capture);
  const dds_entity_t participant =
      dds_create_participant(static_cast<dds_domainid_t>(options.domain_id), qos.get(), nullptr);
  if (security.has_value()) dds_set_log_sink(nullptr, nullptr);
  if (participant < 0) {
    const std::string why =
        security.has_value()
            ? absl::StrCat(" with DDS Security role '", options.security_role, "' of '",
                           options.security_dir, "'",
                           capture.text.empty() ? "" : absl::StrCat(": ", capture.text))
            : std::string();
    return DdsError(participant, absl::StrCat("creating a participant on domain ",
                                              options.domain_id, " (", config.source, ")", why));
  }
  if (security.has_value()) {
    COSAFE_LOG_DEBUG("transport(cyclonedds): participant '{}' on domain {} with DDS Security as '{}'",
                     options.participant_name, options.domain_id, options.security_role);
  }
  return std::unique_ptr<Bus>(
      std::make_unique<CycloneBus>(options, std::move(domain), Entity(participant)));
}

absl::Status RegisterCycloneDdsBackend() {
  static std::once_flag once;
  static absl::Status* result = nullptr;
  std::call_once(once, [] {
    result = new absl::Status(RegisterBusBackend("cyclonedds", &CreateCycloneDdsBus));
  });
  return *result;
}

}  // namespace cosafe::transport
