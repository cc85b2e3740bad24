#include "libs/transport/fastdds/fastdds_bus.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <deque>
#include <exception>
#include <map>
#include <mutex>
#include <set>
#include <shared_mutex>
#include <string>
#include <thread>
#include <unordered_map>
#include <utility>
#include <vector>

#include "absl/strings/str_cat.h"
#include "fastdds/dds/domain/DomainParticipant.hpp"
#include "fastdds/dds/domain/DomainParticipantFactory.hpp"
#include "fastdds/dds/publisher/DataWriter.hpp"
#include "fastdds/dds/publisher/DataWriterListener.hpp"
#include "fastdds/dds/publisher/Publisher.hpp"
#include "fastdds/dds/subscriber/DataReader.hpp"
#include "fastdds/dds/subscriber/DataReaderListener.hpp"
#include "fastdds/dds/subscriber/SampleInfo.hpp"
#include "fastdds/dds/subscriber/Subscriber.hpp"
#include "fastdds/dds/topic/Topic.hpp"
#include "fastdds/dds/topic/TypeSupport.hpp"
#include "fastrtps/xmlparser/XMLProfileManager.h"
#include "libs/core/logging.h"
#include "libs/transport/fastdds/fastdds_convert.h"
#include "libs/transport/fastdds/fastdds_qos.h"

namespace cosafe::transport {
namespace fastdds_backend {
namespace {

namespace dds = eprosima::fastdds::dds;
using eprosima::fastrtps::types::ReturnCode_t;
using Clock = std::chrono::steady_clock;

// Highest domain id whose ports fit in 16 bits (7400 + 250 * id + offsets).
constexpr int kMaxDomainId = 232;

// Logs the first occurrences of a repeated event, then every 1000th.
bool ShouldLog(uint64_t n) { return n <= 10 || n % 1000 == 0; }

// ---- Participant -------------------------------------------------------------

// One DomainParticipant with its Publisher, Subscriber, topics and types.
// Endpoints create and delete their DataWriter / DataReader through it; it
// also keeps the listener objects of deleted endpoints until the
// participant (and with it every Fast DDS thread that may still be running
// a listener) is gone.
class Participant {
 public:
  static absl::StatusOr<std::shared_ptr<Participant>> Create(const BusOptions& options) {
    COSAFE_ASSIGN_OR_RETURN(dds::DomainParticipantQos qos, EffectiveParticipantQos(options));
    eprosima::fastrtps::LibrarySettingsAttributes library =
        eprosima::fastrtps::xmlparser::XMLProfileManager::library_settings();
    library.intraprocess_delivery = eprosima::fastrtps::INTRAPROCESS_OFF;
    eprosima::fastrtps::xmlparser::XMLProfileManager::library_settings(library);

    auto p = std::shared_ptr<Participant>(new Participant(options));
    dds::DomainParticipantFactory* factory = dds::DomainParticipantFactory::get_instance();
    p->participant_ = factory->create_participant(options.domain_id, qos);
    if (p->participant_ == nullptr) {
      const std::string security =
          options.security_dir.empty()
              ? std::string()
              : absl::StrCat("; DDS Security with role '", options.security_role, "' of '",
                             options.security_dir,
                             "': a plugin refused the credentials (certificate chain, "
                             "signature, or a subject / domain the permissions do not grant)");
      return absl::UnavailableError(absl::StrCat(
          "transport(fastdds): could not create participant '", options.participant_name,
          "' on domain ", options.domain_id, security, " (see the Fast DDS log)"));
    }
    p->publisher_ = p->participant_->create_publisher(dds::PublisherQos());
    p->subscriber_ = p->participant_->create_subscriber(dds::SubscriberQos());
    if (p->publisher_ == nullptr || p->subscriber_ == nullptr) {
      return absl::UnavailableError("transport(fastdds): could not create a Publisher/Subscriber");
    }
    COSAFE_LOG_DEBUG("transport(fastdds): participant '{}' on domain {} (UDPv4 127.0.0.1 only{})",
                     options.participant_name, options.domain_id,
                     options.security_dir.empty()
                         ? std::string()
                         : absl::StrCat(", DDS Security as '", options.security_role, "'"));
    return p;
  }

  ~Participant() { Destroy(); }

  // A DataWriter of T on spec.name (creating the topic on first use).
  template <typename T>
  absl::StatusOr<dds::DataWriter*> CreateWriter(const TopicSpec& spec,
                                                dds::DataWriterListener* listener) {
    std::lock_guard<std::mutex> lock(mu_);
    COSAFE_ASSIGN_OR_RETURN(dds::Topic * topic, AcquireTopicLocked<T>(spec.name));
    dds::DataWriter* w = publisher_->create_datawriter(topic, WriterQos(spec.qos), listener,
                                                       dds::StatusMask::offered_incompatible_qos());
    if (w == nullptr) {
      ReleaseTopicLocked(spec.name);
      if (!options_.security_dir.empty()) return Refused("publish", spec.name);
      return absl::InternalError(
          absl::StrCat("transport(fastdds): create_datawriter failed on topic '", spec.name,
                       "' with QoS ", QosToString(spec.qos)));
    }
    return w;
  }

  template <typename T>
  absl::StatusOr<dds::DataReader*> CreateReader(const TopicSpec& spec,
                                                dds::DataReaderListener* listener) {
    std::lock_guard<std::mutex> lock(mu_);
    COSAFE_ASSIGN_OR_RETURN(dds::Topic * topic, AcquireTopicLocked<T>(spec.name));
    dds::StatusMask mask = dds::StatusMask::data_available();
    mask << dds::StatusMask::requested_incompatible_qos();
    dds::DataReader* r = subscriber_->create_datareader(topic, ReaderQos(spec.qos), listener, mask);
    if (r == nullptr) {
      ReleaseTopicLocked(spec.name);
      if (!options_.security_dir.empty()) return Refused("subscribe to", spec.name);
      return absl::InternalError(
          absl::StrCat("transport(fastdds): create_datareader failed on topic '", spec.name,
                       "' with QoS ", QosToString(spec.qos)));
    }
    return r;
  }

  void DeleteWriter(dds::DataWriter* w, const std::string& topic,
                    std::unique_ptr<dds::DataWriterListener> listener) {
    std::lock_guard<std::mutex> lock(mu_);
    if (participant_ != nullptr) {
      if (publisher_->delete_datawriter(w) != ReturnCode_t::RETCODE_OK) {
        COSAFE_LOG_WARN("transport(fastdds): delete_datawriter failed on topic '{}'", topic);
      }
      ReleaseTopicLocked(topic);
    }
    if (listener) retired_writer_listeners_.push_back(std::move(listener));
  }

  void DeleteReader(dds::DataReader* r, const std::string& topic,
                    std::unique_ptr<dds::DataReaderListener> listener) {
    std::lock_guard<std::mutex> lock(mu_);
    if (participant_ != nullptr) {
      if (subscriber_->delete_datareader(r) != ReturnCode_t::RETCODE_OK) {
        COSAFE_LOG_WARN("transport(fastdds): delete_datareader failed on topic '{}'", topic);
      }
      ReleaseTopicLocked(topic);
    }
    if (listener) retired_reader_listeners_.push_back(std::move(listener));
  }

  // Deletes every DDS entity and the participant. Idempotent.
  void Destroy() {
    std::lock_guard<std::mutex> lock(mu_);
    if (participant_ == nullptr) return;
    if (participant_->delete_contained_entities() != ReturnCode_t::RETCODE_OK) {
      COSAFE_LOG_WARN("transport(fastdds): delete_contained_entities failed for '{}'",
                      options_.participant_name);
    }
    if (dds::DomainParticipantFactory::get_instance()->delete_participant(participant_) !=
        ReturnCode_t::RETCODE_OK) {
      COSAFE_LOG_WARN("transport(fastdds): delete_participant failed for '{}'",
                      options_.participant_name);
    }
    participant_ = nullptr;
    publisher_ = nullptr;
    subscriber_ = nullptr;
    topics_.clear();
    retired_writer_listeners_.clear();
    retired_reader_listeners_.clear();
  }

 private:
  struct TopicEntry {
    dds::Topic* topic = nullptr;
    MessageType type = MessageType::kObservationBatch;
    int refs = 0;
  };

  explicit Participant(BusOptions options) : options_(std::move(options)) {}

  // A secured participant's DataWriter / DataReader creation fails when the
  // access-control plugin finds no grant (Fast DDS says why in its log only).
  absl::Status Refused(absl::string_view action, const std::string& topic) const {
    return absl::PermissionDeniedError(absl::StrCat(
        "transport(fastdds): DDS Security role '", options_.security_role, "' (permissions in '",
        options_.security_dir, "') may not ", action, " topic '", topic,
        "' (the endpoint was refused; the Fast DDS log names the missing grant)"));
  }

  template <typename T>
  absl::StatusOr<dds::Topic*> AcquireTopicLocked(const std::string& name) {
    if (participant_ == nullptr) {
      return absl::FailedPreconditionError("transport(fastdds): the participant was deleted");
    }
    auto it = topics_.find(name);
    if (it != topics_.end()) {
      if (it->second.type != T::kType) {
        return absl::InvalidArgumentError(absl::StrCat("topic '", name, "' carries ",
                                                       MessageTypeName(it->second.type), ", not ",
                                                       MessageTypeName(T::kType)));
      }
      ++it->second.refs;
      return it->second.topic;
    }
    const std::string type_name(MessageTypeName(T::kType));
    if (registered_.count(T::kType) == 0) {
      dds::TypeSupport type(new typename WireOf<T>::PubSub());
      if (type.get_type_name() != type_name) {
        return absl::InternalError(absl::StrCat("transport(fastdds): generated type is named '",
                                                type.get_type_name(), "', expected '", type_name,
                                                "' (idl/cosafe.idl and messages.h disagree)"));
      }
      if (type.register_type(participant_) != ReturnCode_t::RETCODE_OK) {
        return absl::InternalError(
            absl::StrCat("transport(fastdds): register_type failed for ", type_name));
      }
      registered_.insert(T::kType);
    }
    dds::Topic* topic = participant_->create_topic(name, type_name, dds::TopicQos());
    if (topic == nullptr) {
      return absl::InternalError(absl::StrCat("transport(fastdds): create_topic failed for '", name,
                                              "' (", type_name, ")"));
    }
    topics_[name] = TopicEntry{topic, T::kType, 1};
    return topic;
  }

  void ReleaseTopicLocked(const std::string& name) {
    auto it = topics_.find(name);
    if (it == topics_.end() || --it->second.refs > 0) return;
    if (participant_->delete_topic(it->second.topic) != ReturnCode_t::RETCODE_OK) {
      COSAFE_LOG_WARN("transport(fastdds): delete_topic failed for '{}'", name);
    }
    topics_.erase(it);
  }

  const BusOptions options_;
  std::mutex mu_;  // guards everything below and every entity creation / deletion
  dds::DomainParticipant* participant_ = nullptr;
  dds::Publisher* publisher_ = nullptr;
  dds::Subscriber* subscriber_ = nullptr;
  std::map<std::string, TopicEntry> topics_;
  std::set<MessageType> registered_;
  std::vector<std::unique_ptr<dds::DataWriterListener>> retired_writer_listeners_;
  std::vector<std::unique_ptr<dds::DataReaderListener>> retired_reader_listeners_;
};

// ---- Publishers --------------------------------------------------------------

class WriterListener final : public dds::DataWriterListener {
 public:
  WriterListener(std::string topic, QosProfile qos)
      : topic_(std::move(topic)), qos_(std::move(qos)) {}

  void on_offered_incompatible_qos(dds::DataWriter*,
                                   const dds::OfferedIncompatibleQosStatus& status) override {
    COSAFE_LOG_WARN(
        "transport(fastdds): topic '{}': a subscriber's QoS does not match publisher QoS {} "
        "(DDS policy id {}); nothing is delivered between them",
        topic_, QosToString(qos_), status.last_policy_id);
  }

 private:
  const std::string topic_;
  const QosProfile qos_;
};

// A DataWriter and the Publish loop (type-independent part).
class WriterCore {
 public:
  WriterCore(TopicSpec spec, std::shared_ptr<Participant> participant)
      : spec_(std::move(spec)), participant_(std::move(participant)) {}
  virtual ~WriterCore() = default;

  void Attach(dds::DataWriter* writer, std::unique_ptr<dds::DataWriterListener> listener) {
    std::unique_lock<std::shared_mutex> lock(use_mu_);
    writer_ = writer;
    listener_ = std::move(listener);
  }

  virtual absl::Status Publish(std::shared_ptr<void> sample) = 0;

  PublisherStats stats() const {
    PublisherStats s;
    s.published = published_.load(std::memory_order_relaxed);
    s.timeouts = timeouts_.load(std::memory_order_relaxed);
    s.cancelled = cancelled_.load(std::memory_order_relaxed);
    return s;
  }

  int matched_subscribers() const {
    std::shared_lock<std::shared_mutex> lock(use_mu_);
    if (writer_ == nullptr) return 0;
    dds::PublicationMatchedStatus status;
    if (writer_->get_publication_matched_status(status) != ReturnCode_t::RETCODE_OK) return 0;
    return status.current_count;
  }

  // Later and blocked Publish calls return Cancelled (a blocked one within
  // one slice); then the DataWriter is deleted. Idempotent.
  void Close() {
    closed_.store(true, std::memory_order_release);
    dds::DataWriter* writer = nullptr;
    std::unique_ptr<dds::DataWriterListener> listener;
    {
      std::unique_lock<std::shared_mutex> lock(use_mu_);  // waits for in-flight Publish calls
      writer = std::exchange(writer_, nullptr);
      listener = std::move(listener_);
    }
    if (writer != nullptr) participant_->DeleteWriter(writer, spec_.name, std::move(listener));
  }

 protected:
  absl::Status Cancelled(absl::string_view why) {
    cancelled_.fetch_add(1, std::memory_order_relaxed);
    return absl::CancelledError(absl::StrCat("topic '", spec_.name, "': ", why));
  }

  // Writes `wire` (the generated type of spec_.type), retrying slices of
  // back-pressure until max_blocking_time.
  absl::Status Write(void* wire) {
    if (closed_.load(std::memory_order_acquire)) {
      return Cancelled("publisher is closed (bus stopped)");
    }
    std::shared_lock<std::shared_mutex> use(use_mu_);
    if (writer_ == nullptr) return Cancelled("publisher is closed (bus stopped)");
    std::lock_guard<std::mutex> order(order_mu_);  // samples leave in the order of the calls
    const Clock::time_point deadline =
        Clock::now() + absl::ToChronoNanoseconds(spec_.qos.max_blocking_time);
    for (;;) {
      if (closed_.load(std::memory_order_acquire)) {
        return Cancelled("publisher closed while blocked (bus stopped)");
      }
      ReturnCode_t rc = ReturnCode_t::RETCODE_ERROR;
      try {
        rc = writer_->write(wire, dds::HANDLE_NIL);
      } catch (const std::exception& e) {
        return absl::InternalError(
            absl::StrCat("topic '", spec_.name, "': DataWriter::write threw: ", e.what()));
      }
      if (rc == ReturnCode_t::RETCODE_OK) {
        published_.fetch_add(1, std::memory_order_relaxed);
        return absl::OkStatus();
      }
      if (rc != ReturnCode_t::RETCODE_TIMEOUT && rc != ReturnCode_t::RETCODE_OUT_OF_RESOURCES) {
        return absl::InternalError(absl::StrCat(
            "topic '", spec_.name, "': DataWriter::write failed (Fast DDS code ", rc(), ")"));
      }
      if (Clock::now() >= deadline) {
        timeouts_.fetch_add(1, std::memory_order_relaxed);
        return absl::DeadlineExceededError(
            absl::StrCat("topic '", spec_.name, "': a reliable subscriber's queue stayed full (",
                         spec_.qos.max_queue, " samples) for ",
                         absl::FormatDuration(spec_.qos.max_blocking_time)));
      }
      // OUT_OF_RESOURCES (a limit Fast DDS does not wait on) returns at
      // once: wait a little instead of spinning.
      if (rc == ReturnCode_t::RETCODE_OUT_OF_RESOURCES) {
        std::this_thread::sleep_for(std::chrono::milliseconds(1));
      }
    }
  }

  const TopicSpec spec_;

 private:
  const std::shared_ptr<Participant> participant_;
  std::atomic<bool> closed_{false};
  mutable std::shared_mutex use_mu_;  // shared: a call using writer_; unique: Attach / Close
  std::mutex order_mu_;
  dds::DataWriter* writer_ = nullptr;                  // guarded by use_mu_
  std::unique_ptr<dds::DataWriterListener> listener_;  // guarded by use_mu_
  std::atomic<uint64_t> published_{0};
  std::atomic<uint64_t> timeouts_{0};
  std::atomic<uint64_t> cancelled_{0};
};

template <typename T>
class TypedWriter final : public WriterCore {
 public:
  using WriterCore::WriterCore;

  absl::Status Publish(std::shared_ptr<void> sample) override {
    if (sample == nullptr) return absl::InvalidArgumentError("Publish: null sample");
    typename WireOf<T>::Wire wire;
    ToWire(*static_cast<const T*>(sample.get()), wire);
    return Write(&wire);
  }
};

class FastDdsPublisher final : public ErasedPublisher {
 public:
  explicit FastDdsPublisher(std::shared_ptr<WriterCore> core) : core_(std::move(core)) {}
  ~FastDdsPublisher() override { core_->Close(); }
  absl::Status Publish(std::shared_ptr<void> sample) override {
    return core_->Publish(std::move(sample));
  }
  PublisherStats stats() const override { return core_->stats(); }
  int matched_subscribers() const override { return core_->matched_subscribers(); }

 private:
  std::shared_ptr<WriterCore> core_;
};

// ---- Subscribers -------------------------------------------------------------

struct Entry {
  std::shared_ptr<void> sample;
  std::string key;  // instance key (keep-last queues only)
};

// The subscriber's queue: FIFO with per-instance counts for keep-last.
class KeyedQueue {
 public:
  size_t size() const { return q_.size(); }
  bool empty() const { return q_.empty(); }
  size_t CountOf(const std::string& key) const {
    auto it = counts_.find(key);
    return it == counts_.end() ? 0 : it->second;
  }
  void Push(Entry e) {
    ++counts_[e.key];
    q_.push_back(std::move(e));
  }
  Entry PopFront() {
    Entry e = std::move(q_.front());
    q_.pop_front();
    Uncount(e.key);
    return e;
  }
  void EvictOldestOf(const std::string& key) {
    auto it = std::find_if(q_.begin(), q_.end(), [&](const Entry& e) { return e.key == key; });
    if (it == q_.end()) return;
    q_.erase(it);
    Uncount(key);
  }
  std::deque<Entry> TakeEverything() {
    counts_.clear();
    return std::exchange(q_, {});
  }

 private:
  void Uncount(const std::string& key) {
    auto it = counts_.find(key);
    if (it != counts_.end() && --it->second == 0) counts_.erase(it);
  }

  std::deque<Entry> q_;
  std::unordered_map<std::string, size_t> counts_;
};

class ReaderCore;

// Forwards DDS events to the subscriber while it exists; outlives it (kept
// by the Participant) so a late Fast DDS callback never touches freed memory.
class ReaderListener final : public dds::DataReaderListener {
 public:
  ReaderListener(std::weak_ptr<ReaderCore> core, std::string topic, QosProfile qos)
      : core_(std::move(core)), topic_(std::move(topic)), qos_(std::move(qos)) {}

  void on_data_available(dds::DataReader*) override;
  void on_requested_incompatible_qos(dds::DataReader*,
                                     const dds::RequestedIncompatibleQosStatus& status) override {
    COSAFE_LOG_WARN(
        "transport(fastdds): topic '{}': subscriber QoS {} does not match a publisher's QoS "
        "(DDS policy id {}); nothing is delivered between them",
        topic_, QosToString(qos_), status.last_policy_id);
  }

 private:
  const std::weak_ptr<ReaderCore> core_;
  const std::string topic_;
  const QosProfile qos_;
};

// A DataReader, the subscriber's queue and (callback style) its delivery
// thread. Type-independent part; TypedReader<T> takes and converts.
class ReaderCore : public std::enable_shared_from_this<ReaderCore> {
 public:
  ReaderCore(ReaderSpec spec, std::shared_ptr<Participant> participant)
      : spec_(std::move(spec)),
        participant_(std::move(participant)),
        keep_last_(spec_.topic.qos.history == HistoryKind::kKeepLast),
        blocks_writer_(ReaderBlocksWriter(spec_.topic.qos)) {}
  virtual ~ReaderCore() = default;

  void Attach(dds::DataReader* reader, std::unique_ptr<dds::DataReaderListener> listener) {
    {
      std::lock_guard<std::mutex> lock(pump_mu_);
      reader_ = reader;
      listener_ = std::move(listener);
    }
    Pump();  // samples that arrived while the reader was being created
    if (spec_.callback) {
      std::lock_guard<std::mutex> lock(thread_mu_);
      thread_ = std::thread([self = shared_from_this()] { self->DeliveryLoop(); });
      delivery_id_ = thread_.get_id();
    }
  }

  int matched_publishers() {
    int count = 0;
    {
      std::lock_guard<std::mutex> lock(pump_mu_);
      dds::SubscriptionMatchedStatus status;
      if (reader_ != nullptr &&
          reader_->get_subscription_matched_status(status) == ReturnCode_t::RETCODE_OK) {
        count = status.current_count;
      }
    }
    // A Pump that found pump_mu_ held here left its samples to the holder.
    if (pump_pending_.load()) Pump();
    return count;
  }

  // Moves samples from the DataReader into the queue. Never blocks: if
  // another thread is draining, it is told to drain again and this returns.
  void Pump() {
    pump_pending_.store(true);
    while (pump_pending_.load()) {
      std::unique_lock<std::mutex> lock(pump_mu_, std::try_to_lock);
      if (!lock.owns_lock()) return;  // the holder re-checks pump_pending_ after unlocking
      pump_pending_.store(false);
      if (reader_ == nullptr) return;
      while (!(blocks_writer_ && QueueFull()) && TakeOneLocked(*reader_)) {
      }
    }
  }

  std::shared_ptr<void> Take(absl::Duration timeout) {
    if (spec_.callback) return nullptr;
    if (blocks_writer_) Pump();
    std::shared_ptr<void> out;
    {
      std::unique_lock<std::mutex> lock(mu_);
      auto ready = [&] { return closed_ || !queue_.empty(); };
      if (timeout > absl::ZeroDuration() && !ready()) {
        if (timeout >= absl::Hours(24 * 365)) {
          not_empty_.wait(lock, ready);
        } else {
          not_empty_.wait_for(lock, absl::ToChronoNanoseconds(timeout), ready);
        }
      }
      if (closed_ || queue_.empty()) return nullptr;
      out = queue_.PopFront().sample;
      delivered_.fetch_add(1, std::memory_order_relaxed);
    }
    if (blocks_writer_) Pump();
    return out;
  }

  std::vector<std::shared_ptr<void>> TakeAll(size_t max_samples) {
    std::vector<std::shared_ptr<void>> out;
    if (spec_.callback) return out;
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (closed_) return out;
      while (!queue_.empty() && out.size() < max_samples) out.push_back(queue_.PopFront().sample);
      delivered_.fetch_add(out.size(), std::memory_order_relaxed);
    }
    if (blocks_writer_ && !out.empty()) Pump();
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

  // Stops taking from DDS, discards queued samples, wakes readers, waits for
  // a running callback (unless called from that callback), then deletes the
  // DataReader. Idempotent; concurrent calls all wait for the callback.
  void Close() {
    dds::DataReader* reader = nullptr;
    std::unique_ptr<dds::DataReaderListener> listener;
    {
      std::lock_guard<std::mutex> lock(pump_mu_);  // waits for a drain in progress
      reader = std::exchange(reader_, nullptr);
      listener = std::move(listener_);
    }
    std::deque<Entry> discarded;  // destroyed outside the lock
    {
      std::lock_guard<std::mutex> lock(mu_);
      closed_ = true;
      discarded = queue_.TakeEverything();
    }
    not_empty_.notify_all();
    JoinDelivery();
    if (reader != nullptr) {
      participant_->DeleteReader(reader, spec_.topic.name, std::move(listener));
    }
  }

 protected:
  // Takes one sample from `reader` into the queue (or counts it). False when
  // the reader holds no sample. Runs with pump_mu_ held.
  virtual bool TakeOneLocked(dds::DataReader& reader) = 0;

  void CountReceived() { received_.fetch_add(1, std::memory_order_relaxed); }
  void CountFiltered() { filtered_.fetch_add(1, std::memory_order_relaxed); }

  void Reject(const absl::Status& why) {
    const uint64_t n = rejected_.fetch_add(1, std::memory_order_relaxed) + 1;
    if (ShouldLog(n)) {
      COSAFE_LOG_WARN("transport(fastdds): topic '{}': invalid sample rejected ({} so far): {}",
                      spec_.topic.name, n, std::string(why.message()));
    }
  }

  // Applies the queue's QoS: keep-last replaces the oldest sample of the
  // instance, a full keep-all queue drops the newcomer (best effort; a
  // blocking reader never gets here full).
  void Enqueue(std::shared_ptr<void> sample, std::string key) {
    const QosProfile& q = spec_.topic.qos;
    const auto max_queue = static_cast<size_t>(q.max_queue);
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (closed_) return;
      if (keep_last_) {
        if (queue_.CountOf(key) >= static_cast<size_t>(q.depth)) {
          queue_.EvictOldestOf(key);
          dropped_.fetch_add(1, std::memory_order_relaxed);
        }
        if (queue_.size() >= max_queue) {
          queue_.PopFront();
          dropped_.fetch_add(1, std::memory_order_relaxed);
        }
      } else if (queue_.size() >= max_queue) {
        dropped_.fetch_add(1, std::memory_order_relaxed);
        return;
      }
      queue_.Push({std::move(sample), std::move(key)});
    }
    not_empty_.notify_one();
  }

  const ReaderSpec spec_;
  const std::shared_ptr<Participant> participant_;
  const bool keep_last_;
  const bool blocks_writer_;

 private:
  bool QueueFull() {
    std::lock_guard<std::mutex> lock(mu_);
    return queue_.size() >= static_cast<size_t>(spec_.topic.qos.max_queue);
  }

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
      if (blocks_writer_) Pump();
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
    if (ShouldLog(n)) {
      COSAFE_LOG_ERROR("transport(fastdds): topic '{}': callback threw ({} so far): {}",
                       spec_.topic.name, n, what);
    }
  }

  // Joins the delivery thread outside thread_mu_ (a callback destroying its
  // own subscriber must be able to get here while Stop is joining it); from
  // the delivery thread itself the thread is detached instead.
  void JoinDelivery() {
    std::thread joiner;
    {
      std::unique_lock<std::mutex> lock(thread_mu_);
      const bool self = std::this_thread::get_id() == delivery_id_;
      if (thread_.joinable()) {
        if (self) {
          thread_.detach();
          return;
        }
        joiner = std::move(thread_);
        joining_ = true;
      } else {
        if (!self) joined_.wait(lock, [&] { return !joining_; });
        return;
      }
    }
    joiner.join();
    {
      std::lock_guard<std::mutex> lock(thread_mu_);
      joining_ = false;
    }
    joined_.notify_all();
  }

  std::mutex pump_mu_;  // held while draining; guards reader_ and listener_
  std::atomic<bool> pump_pending_{false};
  dds::DataReader* reader_ = nullptr;
  std::unique_ptr<dds::DataReaderListener> listener_;

  std::mutex mu_;  // guards queue_ and closed_
  std::condition_variable not_empty_;
  KeyedQueue queue_;
  bool closed_ = false;

  std::mutex thread_mu_;
  std::condition_variable joined_;
  std::thread thread_;           // guarded by thread_mu_
  std::thread::id delivery_id_;  // guarded by thread_mu_
  bool joining_ = false;         // guarded by thread_mu_

  std::atomic<uint64_t> received_{0};
  std::atomic<uint64_t> delivered_{0};
  std::atomic<uint64_t> dropped_{0};
  std::atomic<uint64_t> rejected_{0};
  std::atomic<uint64_t> filtered_{0};
  std::atomic<uint64_t> callback_errors_{0};
};

void ReaderListener::on_data_available(dds::DataReader*) {
  if (auto core = core_.lock()) core->Pump();
}

template <typename T>
class TypedReader final : public ReaderCore {
 public:
  using ReaderCore::ReaderCore;

 protected:
  bool TakeOneLocked(dds::DataReader& reader) override {
    typename WireOf<T>::Wire wire;
    dds::SampleInfo info;
    if (reader.take_next_sample(&wire, &info) != ReturnCode_t::RETCODE_OK) return false;
    if (!info.valid_data) return true;  // an instance state change, not a sample
    CountReceived();
    auto sample = std::make_shared<T>();
    absl::Status status = FromWire(wire, *sample);
    if (status.ok()) status = sample->Validate();
    if (!status.ok()) {
      Reject(status);
      return true;
    }
    if (!spec_.options.Accepts(T::kType, sample.get())) {
      CountFiltered();
      return true;
    }
    std::string key = keep_last_ ? sample->InstanceKey() : std::string();
    Enqueue(std::move(sample), std::move(key));
    return true;
  }
};

class FastDdsSubscriber final : public ErasedSubscriber {
 public:
  explicit FastDdsSubscriber(std::shared_ptr<ReaderCore> core) : core_(std::move(core)) {}
  ~FastDdsSubscriber() override { core_->Close(); }
  std::shared_ptr<void> Take(absl::Duration timeout) override { return core_->Take(timeout); }
  std::vector<std::shared_ptr<void>> TakeAll(size_t max_samples) override {
    return core_->TakeAll(max_samples);
  }
  SubscriberStats stats() const override { return core_->stats(); }
  int matched_publishers() const override { return core_->matched_publishers(); }

 private:
  std::shared_ptr<ReaderCore> core_;
};

// ---- The bus -----------------------------------------------------------------

class FastDdsBus final : public Bus {
 public:
  FastDdsBus(BusOptions options, std::shared_ptr<Participant> participant)
      : options_(std::move(options)), participant_(std::move(participant)) {}
  ~FastDdsBus() override { Stop(); }

  absl::string_view backend_name() const override { return "fastdds"; }

  void Stop() override {
    std::vector<std::weak_ptr<WriterCore>> writers;
    std::vector<std::weak_ptr<ReaderCore>> readers;
    {
      std::lock_guard<std::mutex> lock(mu_);
      stopped_ = true;
      writers.swap(writers_);
      readers.swap(readers_);
    }
    // Publishers first: a callback blocked publishing returns Cancelled, so
    // joining the delivery threads below cannot wait on it.
    for (auto& w : writers) {
      if (auto core = w.lock()) core->Close();
    }
    for (auto& r : readers) {
      if (auto core = r.lock()) core->Close();
    }
    participant_->Destroy();
  }

  absl::StatusOr<std::unique_ptr<ErasedPublisher>> CreateErasedPublisher(
      const TopicSpec& spec) override {
    std::lock_guard<std::mutex> lock(mu_);
    if (stopped_) return absl::FailedPreconditionError("fastdds bus is stopped");
    return VisitMessageType(
        spec.type, [&](auto tag) -> absl::StatusOr<std::unique_ptr<ErasedPublisher>> {
          using T = typename decltype(tag)::type;
          auto core = std::make_shared<TypedWriter<T>>(spec, participant_);
          auto listener = std::make_unique<WriterListener>(spec.name, spec.qos);
          COSAFE_ASSIGN_OR_RETURN(dds::DataWriter * writer,
                                  participant_->CreateWriter<T>(spec, listener.get()));
          core->Attach(writer, std::move(listener));
          Prune(writers_);
          writers_.push_back(core);
          return std::make_unique<FastDdsPublisher>(std::move(core));
        });
  }

  absl::StatusOr<std::unique_ptr<ErasedSubscriber>> CreateErasedSubscriber(
      const ReaderSpec& spec) override {
    std::lock_guard<std::mutex> lock(mu_);
    if (stopped_) return absl::FailedPreconditionError("fastdds bus is stopped");
    return VisitMessageType(
        spec.topic.type, [&](auto tag) -> absl::StatusOr<std::unique_ptr<ErasedSubscriber>> {
          using T = typename decltype(tag)::type;
          auto core = std::make_shared<TypedReader<T>>(spec, participant_);
          auto listener = std::make_unique<ReaderListener>(core, spec.topic.name, spec.topic.qos);
          COSAFE_ASSIGN_OR_RETURN(dds::DataReader * reader,
                                  participant_->CreateReader<T>(spec.topic, listener.get()));
          core->Attach(reader, std::move(listener));
          Prune(readers_);
          readers_.push_back(core);
          return std::make_unique<FastDdsSubscriber>(std::move(core));
        });
  }

 private:
  template <typename T>
  static void Prune(std::vector<std::weak_ptr<T>>& v) {
    v.erase(std::remove_if(v.begin(), v.end(), [](const auto& w) { return w.expired(); }), v.end());
  }

  const BusOptions options_;
  const std::shared_ptr<Participant> participant_;
  std::mutex mu_;
  bool stopped_ = false;                            // guarded by mu_
  std::vector<std::weak_ptr<WriterCore>> writers_;  // guarded by mu_
  std::vector<std::weak_ptr<ReaderCore>> readers_;  // guarded by mu_
};

}  // namespace
}  // namespace fastdds_backend

absl::StatusOr<std::unique_ptr<Bus>> CreateFastDdsBus(const BusOptions& options) {
  if (options.domain_id < 0 || options.domain_id > fastdds_backend::kMaxDomainId) {
    return absl::InvalidArgumentError(
        absl::StrCat("BusOptions.domain_id must be in [0, ", fastdds_backend::kMaxDomainId,
                     "] for Fast DDS (UDP ports 7400 + 250 * id), got ", options.domain_id));
  }
  if (options.participant_name.empty()) {
    return absl::InvalidArgumentError("BusOptions.participant_name must not be empty");
  }
  COSAFE_ASSIGN_OR_RETURN(std::shared_ptr<fastdds_backend::Participant> participant,
                          fastdds_backend::Participant::Create(options));
  return std::make_unique<fastdds_backend::FastDdsBus>(options, std::move(participant));
}

absl::Status RegisterFastDdsBackend() {
  static std::mutex* mu = new std::mutex;
  static bool registered = false;
  std::lock_guard<std::mutex> lock(*mu);
  if (registered) return absl::OkStatus();
  COSAFE_RETURN_IF_ERROR(RegisterBusBackend("fastdds", &CreateFastDdsBus));
  registered = true;
  return absl::OkStatus();
}

}  // namespace cosafe::transport
