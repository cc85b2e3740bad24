#include "libs/transport/inproc_bus.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <deque>
#include <exception>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <unordered_map>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "libs/core/logging.h"

namespace cosafe::transport {
namespace {

using Clock = std::chrono::steady_clock;

// A deadline that may be infinite (std::condition_variable cannot wait until
// time_point::max() portably).
struct Deadline {
  bool infinite = false;
  Clock::time_point at{};

  static Deadline After(absl::Duration d) {
    if (d >= absl::Hours(24 * 365)) return {true, {}};
    if (d < absl::ZeroDuration()) d = absl::ZeroDuration();
    return {false, Clock::now() + absl::ToChronoNanoseconds(d)};
  }
};

// Waits on `cv` until `pred` or the deadline; returns pred().
template <typename Pred>
bool WaitUntil(std::condition_variable& cv, std::unique_lock<std::mutex>& lock,
               const Deadline& deadline, Pred pred) {
  if (deadline.infinite) {
    cv.wait(lock, pred);
    return true;
  }
  return cv.wait_until(lock, deadline.at, pred);
}

struct Entry {
  std::shared_ptr<void> sample;
  std::string key;  // instance key; empty when the queue does not track keys
};

// FIFO of samples with per-instance counts (for keep-last history).
class KeyedQueue {
 public:
  explicit KeyedQueue(bool track_keys) : track_keys_(track_keys) {}

  size_t size() const { return q_.size(); }
  bool empty() const { return q_.empty(); }
  const std::deque<Entry>& entries() const { return q_; }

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
  // Removes the oldest sample of instance `key` (there must be one).
  void EvictOldestOf(const std::string& key) {
    for (auto it = q_.begin(); it != q_.end(); ++it) {
      if (it->key == key) {
        Uncount(key);
        q_.erase(it);
        return;
      }
    }
  }
  void Clear() {
    q_.clear();
    counts_.clear();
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

class SubscriberState;
class PublisherState;
using SubscriberList = std::vector<std::shared_ptr<SubscriberState>>;

struct TopicState {
  TopicState(std::string n, MessageType t) : name(std::move(n)), type(t) {}
  const std::string name;
  const MessageType type;
  std::mutex mu;
  // Copy-on-write snapshot: a publisher copies the pointer under `mu` and
  // delivers without holding it.
  std::shared_ptr<const SubscriberList> subscribers = std::make_shared<const SubscriberList>();
  std::vector<PublisherState*> publishers;  // guarded by mu
};

bool KeepLast(const QosProfile& q) { return q.history == HistoryKind::kKeepLast; }

// Whether a publish blocks (back-pressure) on a full queue of this reader.
bool Blocks(const QosProfile& writer, const QosProfile& reader) {
  return writer.reliability == Reliability::kReliable &&
         reader.reliability == Reliability::kReliable && reader.history == HistoryKind::kKeepAll;
}

void LogIncompatible(const std::string& topic, const QosProfile& writer, const QosProfile& reader) {
  COSAFE_LOG_WARN(
      "transport(inproc): topic '{}': subscriber QoS {} does not match publisher QoS {} "
      "(DDS rules); nothing is delivered between them",
      topic, QosToString(reader), QosToString(writer));
}

class SubscriberState {
 public:
  SubscriberState(ReaderSpec spec, std::shared_ptr<TopicState> topic)
      : spec_(std::move(spec)), topic_(std::move(topic)), queue_(KeepLast(spec_.topic.qos)) {}

  const QosProfile& qos() const { return spec_.topic.qos; }
  bool keep_last() const { return KeepLast(qos()); }
  int matched_publishers() const;  // defined after PublisherState

  // Hands one sample to this subscriber (publisher side). OK also when the
  // sample was rejected, filtered or dropped; DeadlineExceeded when a
  // blocking wait for room timed out; Cancelled when `publisher_closed` was
  // set while waiting.
  absl::Status Offer(const std::shared_ptr<void>& sample, const std::string& key, bool valid,
                     bool block, const Deadline& deadline,
                     const std::atomic<bool>& publisher_closed) {
    received_.fetch_add(1, std::memory_order_relaxed);
    if (!valid) {
      rejected_.fetch_add(1, std::memory_order_relaxed);
      return absl::OkStatus();
    }
    if (!spec_.options.Accepts(spec_.topic.type, sample.get())) {
      filtered_.fetch_add(1, std::memory_order_relaxed);
      return absl::OkStatus();
    }
    const QosProfile& q = qos();
    const auto max_queue = static_cast<size_t>(q.max_queue);
    std::unique_lock<std::mutex> lock(mu_);
    if (closed_) return absl::OkStatus();
    if (KeepLast(q)) {
      if (queue_.CountOf(key) >= static_cast<size_t>(q.depth)) {
        queue_.EvictOldestOf(key);
        dropped_.fetch_add(1, std::memory_order_relaxed);
      }
      if (queue_.size() >= max_queue) {
        queue_.PopFront();
        dropped_.fetch_add(1, std::memory_order_relaxed);
      }
      queue_.Push({sample, key});
    } else {
      if (queue_.size() >= max_queue) {
        if (!block) {
          dropped_.fetch_add(1, std::memory_order_relaxed);
          return absl::OkStatus();
        }
        const bool room = WaitUntil(not_full_, lock, deadline, [&] {
          return closed_ || publisher_closed.load(std::memory_order_acquire) ||
                 queue_.size() < max_queue;
        });
        if (publisher_closed.load(std::memory_order_acquire)) {
          return absl::CancelledError(
              absl::StrCat("topic '", spec_.topic.name, "': publisher closed while blocked"));
        }
        if (closed_) return absl::OkStatus();
        if (!room) {
          return absl::DeadlineExceededError(absl::StrCat(
              "topic '", spec_.topic.name, "': a reliable subscriber's queue stayed full (",
              q.max_queue, " samples) for ", absl::FormatDuration(q.max_blocking_time)));
        }
      }
      queue_.Push({sample, std::string()});
    }
    lock.unlock();
    not_empty_.notify_one();
    return absl::OkStatus();
  }

  std::shared_ptr<void> Take(absl::Duration timeout) {
    if (spec_.callback) return nullptr;
    std::shared_ptr<void> out;
    {
      std::unique_lock<std::mutex> lock(mu_);
      auto ready = [&] { return closed_ || !queue_.empty(); };
      if (timeout > absl::ZeroDuration() && !ready()) {
        WaitUntil(not_empty_, lock, Deadline::After(timeout), ready);
      }
      if (closed_ || queue_.empty()) return nullptr;
      out = queue_.PopFront().sample;
      delivered_.fetch_add(1, std::memory_order_relaxed);
    }
    not_full_.notify_all();
    return out;
  }

  std::vector<std::shared_ptr<void>> TakeAll(size_t max_samples) {
    std::vector<std::shared_ptr<void>> out;
    if (spec_.callback) return out;
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (closed_) return out;
      while (!queue_.empty() && out.size() < max_samples) {
        out.push_back(queue_.PopFront().sample);
      }
      delivered_.fetch_add(out.size(), std::memory_order_relaxed);
    }
    if (!out.empty()) not_full_.notify_all();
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

  // Unregisters from the topic and closes the queue (discarding queued
  // samples, waking readers and blocked publishers). Idempotent.
  void Close() {
    {
      std::lock_guard<std::mutex> lock(topic_->mu);
      auto next = std::make_shared<SubscriberList>();
      for (const auto& s : *topic_->subscribers) {
        if (s.get() != this) next->push_back(s);
      }
      topic_->subscribers = std::move(next);
    }
    std::deque<Entry> discarded;  // destroyed outside the lock
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (closed_) return;
      closed_ = true;
      while (!queue_.empty()) discarded.push_back(queue_.PopFront());
    }
    not_empty_.notify_all();
    not_full_.notify_all();
  }

  // Waits for the delivery thread (a callback in progress finishes). From
  // the delivery thread itself (a callback destroying its subscriber or bus)
  // the thread is detached instead; it exits after the callback returns.
  void Join() {
    std::lock_guard<std::mutex> lock(thread_mu_);
    if (!thread_.joinable()) return;
    if (thread_.get_id() == std::this_thread::get_id()) {
      thread_.detach();
    } else {
      thread_.join();
    }
  }

  // Wakes publishers blocked on this queue so they re-check their state.
  void WakePublishers() {
    { std::lock_guard<std::mutex> lock(mu_); }
    not_full_.notify_all();
  }

 private:
  void DeliveryLoop() {
    for (;;) {
      std::shared_ptr<void> sample;
      {
        std::unique_lock<std::mutex> lock(mu_);
        not_empty_.wait(lock, [&] { return closed_ || !queue_.empty(); });
        if (closed_) return;
        sample = queue_.PopFront().sample;
        delivered_.fetch_add(1, std::memory_order_relaxed);
      }
      not_full_.notify_all();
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
      COSAFE_LOG_ERROR("transport(inproc): topic '{}': callback threw ({} so far): {}",
                       spec_.topic.name, n, what);
    }
  }

  const ReaderSpec spec_;
  const std::shared_ptr<TopicState> topic_;

  std::mutex mu_;
  std::condition_variable not_empty_;
  std::condition_variable not_full_;
  KeyedQueue queue_;   // guarded by mu_
  bool closed_ = false;  // guarded by mu_

  std::atomic<uint64_t> received_{0};
  std::atomic<uint64_t> delivered_{0};
  std::atomic<uint64_t> dropped_{0};
  std::atomic<uint64_t> rejected_{0};
  std::atomic<uint64_t> filtered_{0};
  std::atomic<uint64_t> callback_errors_{0};

  std::mutex thread_mu_;
  std::thread thread_;
};

const std::atomic<bool> kNeverClosed{false};

class PublisherState {
 public:
  PublisherState(TopicSpec spec, std::shared_ptr<TopicState> topic)
      : spec_(std::move(spec)), topic_(std::move(topic)), history_(/*track_keys=*/true) {}

  const QosProfile& qos() const { return spec_.qos; }
  bool transient_local() const { return qos().durability == Durability::kTransientLocal; }

  absl::Status Publish(std::shared_ptr<void> sample) {
    if (closed_.load(std::memory_order_acquire)) {
      cancelled_.fetch_add(1, std::memory_order_relaxed);
      return absl::CancelledError(
          absl::StrCat("topic '", spec_.name, "': publisher is closed (bus stopped)"));
    }
    if (sample == nullptr) return absl::InvalidArgumentError("Publish: null sample");
    std::string key;
    bool have_key = false;
    auto ensure_key = [&] {
      if (!have_key) {
        key = InstanceKeyOf(spec_.type, sample.get());
        have_key = true;
      }
    };
    if (transient_local()) ensure_key();

    std::shared_ptr<const SubscriberList> subs;
    {
      std::lock_guard<std::mutex> lock(topic_->mu);
      if (transient_local()) AddToHistoryLocked(sample, key);
      subs = topic_->subscribers;
    }
    if (subs->empty()) {
      published_.fetch_add(1, std::memory_order_relaxed);
      return absl::OkStatus();
    }
    const absl::Status validation = ValidateSample(spec_.type, sample.get());
    if (!validation.ok()) ReportInvalid(validation);
    const Deadline deadline = Deadline::After(qos().max_blocking_time);
    absl::Status result;
    static const std::string kNoKey;
    for (const auto& sub : *subs) {
      if (!QosCompatible(qos(), sub->qos())) continue;
      if (sub->keep_last()) ensure_key();
      absl::Status s = sub->Offer(sample, sub->keep_last() ? key : kNoKey, validation.ok(),
                                  Blocks(qos(), sub->qos()), deadline, closed_);
      if (absl::IsCancelled(s)) {
        cancelled_.fetch_add(1, std::memory_order_relaxed);
        return s;
      }
      if (!s.ok()) result = s;
    }
    if (!result.ok()) {
      timeouts_.fetch_add(1, std::memory_order_relaxed);
      return result;
    }
    published_.fetch_add(1, std::memory_order_relaxed);
    return absl::OkStatus();
  }

  // Replays this publisher's history into a newly joined subscriber; the
  // caller holds topic_->mu and `sub` is not yet visible to publishers.
  void ReplayHistoryLocked(SubscriberState& sub) {
    for (const Entry& e : history_.entries()) {
      const bool valid = ValidateSample(spec_.type, e.sample.get()).ok();
      (void)sub.Offer(e.sample, sub.keep_last() ? e.key : std::string(), valid, /*block=*/false,
                      Deadline{}, kNeverClosed);
    }
  }

  // Closes: later Publish calls and blocked ones return Cancelled; the
  // history is released. Idempotent.
  void Close() {
    if (closed_.exchange(true, std::memory_order_acq_rel)) return;
    std::shared_ptr<const SubscriberList> subs;
    std::deque<Entry> released;
    {
      std::lock_guard<std::mutex> lock(topic_->mu);
      auto& pubs = topic_->publishers;
      pubs.erase(std::remove(pubs.begin(), pubs.end(), this), pubs.end());
      while (!history_.empty()) released.push_back(history_.PopFront());
      subs = topic_->subscribers;
    }
    for (const auto& s : *subs) s->WakePublishers();
  }

  PublisherStats stats() const {
    PublisherStats s;
    s.published = published_.load(std::memory_order_relaxed);
    s.timeouts = timeouts_.load(std::memory_order_relaxed);
    s.cancelled = cancelled_.load(std::memory_order_relaxed);
    return s;
  }

  int matched_subscribers() const {
    std::lock_guard<std::mutex> lock(topic_->mu);
    int n = 0;
    for (const auto& s : *topic_->subscribers) n += QosCompatible(qos(), s->qos()) ? 1 : 0;
    return n;
  }

 private:
  void AddToHistoryLocked(const std::shared_ptr<void>& sample, const std::string& key) {
    if (KeepLast(qos()) && history_.CountOf(key) >= static_cast<size_t>(qos().depth)) {
      history_.EvictOldestOf(key);
    }
    if (history_.size() >= static_cast<size_t>(qos().max_queue)) history_.PopFront();
    history_.Push({sample, key});
  }

  void ReportInvalid(const absl::Status& status) {
    const uint64_t n = invalid_.fetch_add(1, std::memory_order_relaxed) + 1;
    if (n <= 10 || n % 1000 == 0) {
      COSAFE_LOG_WARN("transport(inproc): topic '{}': invalid sample rejected by subscribers ({} so far): {}",
                      spec_.name, n, std::string(status.message()));
    }
  }

  const TopicSpec spec_;
  const std::shared_ptr<TopicState> topic_;
  std::atomic<bool> closed_{false};
  KeyedQueue history_;  // guarded by topic_->mu
  std::atomic<uint64_t> published_{0};
  std::atomic<uint64_t> timeouts_{0};
  std::atomic<uint64_t> cancelled_{0};
  std::atomic<uint64_t> invalid_{0};
};

class Domain {
 public:
  absl::StatusOr<std::shared_ptr<TopicState>> GetTopic(const std::string& name, MessageType type) {
    std::lock_guard<std::mutex> lock(mu_);
    auto it = topics_.find(name);
    if (it == topics_.end()) {
      it = topics_.emplace(name, std::make_shared<TopicState>(name, type)).first;
    } else if (it->second->type != type) {
      return absl::InvalidArgumentError(absl::StrCat("topic '", name, "' carries ",
                                                     MessageTypeName(it->second->type), ", not ",
                                                     MessageTypeName(type)));
    }
    return it->second;
  }

 private:
  std::mutex mu_;
  std::map<std::string, std::shared_ptr<TopicState>> topics_;
};

std::shared_ptr<Domain> AcquireDomain(int id) {
  static std::mutex* mu = new std::mutex;
  static auto* domains = new std::map<int, std::weak_ptr<Domain>>;
  std::lock_guard<std::mutex> lock(*mu);
  std::shared_ptr<Domain> d = (*domains)[id].lock();
  if (d == nullptr) {
    d = std::make_shared<Domain>();
    (*domains)[id] = d;
  }
  return d;
}

class InprocPublisher final : public ErasedPublisher {
 public:
  explicit InprocPublisher(std::shared_ptr<PublisherState> state) : state_(std::move(state)) {}
  ~InprocPublisher() override { state_->Close(); }
  absl::Status Publish(std::shared_ptr<void> sample) override {
    return state_->Publish(std::move(sample));
  }
  PublisherStats stats() const override { return state_->stats(); }
  int matched_subscribers() const override { return state_->matched_subscribers(); }

 private:
  std::shared_ptr<PublisherState> state_;
};

int SubscriberState::matched_publishers() const {
  std::lock_guard<std::mutex> lock(topic_->mu);
  int n = 0;
  for (const PublisherState* p : topic_->publishers) n += QosCompatible(p->qos(), qos()) ? 1 : 0;
  return n;
}

class InprocSubscriber final : public ErasedSubscriber {
 public:
  explicit InprocSubscriber(std::shared_ptr<SubscriberState> state) : state_(std::move(state)) {}
  ~InprocSubscriber() override {
    state_->Close();
    state_->Join();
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

class InprocBus final : public Bus {
 public:
  InprocBus(BusOptions options, std::shared_ptr<Domain> domain)
      : options_(std::move(options)), domain_(std::move(domain)) {}
  ~InprocBus() override { Stop(); }

  absl::string_view backend_name() const override { return "inproc"; }

  void Stop() override {
    std::vector<std::weak_ptr<PublisherState>> pubs;
    std::vector<std::weak_ptr<SubscriberState>> subs;
    {
      std::lock_guard<std::mutex> lock(mu_);
      stopped_ = true;
      pubs.swap(pubs_);
      subs.swap(subs_);
    }
    // Close everything first (wakes blocked publishers, also those blocked
    // inside a callback), then join the delivery threads.
    std::vector<std::shared_ptr<SubscriberState>> live;
    for (auto& w : pubs) {
      if (auto p = w.lock()) p->Close();
    }
    for (auto& w : subs) {
      if (auto s = w.lock()) {
        s->Close();
        live.push_back(std::move(s));
      }
    }
    for (auto& s : live) s->Join();
  }

  absl::StatusOr<std::unique_ptr<ErasedPublisher>> CreateErasedPublisher(
      const TopicSpec& spec) override {
    std::lock_guard<std::mutex> lock(mu_);
    if (stopped_) return absl::FailedPreconditionError("inproc bus is stopped");
    auto topic = domain_->GetTopic(spec.name, spec.type);
    if (!topic.ok()) return topic.status();
    auto state = std::make_shared<PublisherState>(spec, *topic);
    {
      std::lock_guard<std::mutex> tlock((*topic)->mu);
      (*topic)->publishers.push_back(state.get());
      for (const auto& s : *(*topic)->subscribers) {
        if (!QosCompatible(spec.qos, s->qos())) LogIncompatible(spec.name, spec.qos, s->qos());
      }
    }
    Prune(pubs_);
    pubs_.push_back(state);
    return std::make_unique<InprocPublisher>(std::move(state));
  }

  absl::StatusOr<std::unique_ptr<ErasedSubscriber>> CreateErasedSubscriber(
      const ReaderSpec& spec) override {
    std::lock_guard<std::mutex> lock(mu_);
    if (stopped_) return absl::FailedPreconditionError("inproc bus is stopped");
    auto topic = domain_->GetTopic(spec.topic.name, spec.topic.type);
    if (!topic.ok()) return topic.status();
    auto state = std::make_shared<SubscriberState>(spec, *topic);
    {
      TopicState& t = **topic;
      std::lock_guard<std::mutex> tlock(t.mu);
      for (PublisherState* p : t.publishers) {
        if (!QosCompatible(p->qos(), spec.topic.qos)) {
          LogIncompatible(spec.topic.name, p->qos(), spec.topic.qos);
        } else if (spec.topic.qos.durability == Durability::kTransientLocal &&
                   p->transient_local()) {
          p->ReplayHistoryLocked(*state);
        }
      }
      auto next = std::make_shared<SubscriberList>(*t.subscribers);
      next->push_back(state);
      t.subscribers = std::move(next);
    }
    if (spec.callback) state->StartDelivery(state);
    Prune(subs_);
    subs_.push_back(state);
    return std::make_unique<InprocSubscriber>(std::move(state));
  }

 private:
  template <typename T>
  static void Prune(std::vector<std::weak_ptr<T>>& v) {
    v.erase(std::remove_if(v.begin(), v.end(), [](const auto& w) { return w.expired(); }),
            v.end());
  }

  const BusOptions options_;
  const std::shared_ptr<Domain> domain_;
  std::mutex mu_;
  bool stopped_ = false;                        // guarded by mu_
  std::vector<std::weak_ptr<PublisherState>> pubs_;   // guarded by mu_
  std::vector<std::weak_ptr<SubscriberState>> subs_;  // guarded by mu_
};

}  // namespace

absl::StatusOr<std::unique_ptr<Bus>> CreateInprocBus(const BusOptions& options) {
  if (options.domain_id < 0) {
    return absl::InvalidArgumentError(
        absl::StrCat("BusOptions.domain_id must be >= 0, got ", options.domain_id));
  }
  return std::make_unique<InprocBus>(options, AcquireDomain(options.domain_id));
}

}  // namespace cosafe::transport
