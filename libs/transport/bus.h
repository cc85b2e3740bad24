// The transport interface: a Bus (one DDS participant, or one in-process
// endpoint set) creating typed publishers and subscribers for named topics
// with a QoS profile (qos.h). Backends are chosen at run time by name:
//
//   COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<Bus> bus, CreateBus("inproc", {}));
//   COSAFE_ASSIGN_OR_RETURN(auto pub, bus->CreatePublisher<ObservationBatch>(
//                                         kObservationTopic, "batch"));
//   COSAFE_ASSIGN_OR_RETURN(auto sub, bus->CreateSubscriber<ObservationBatch>(
//                                         kObservationTopic, "batch"));
//   COSAFE_RETURN_IF_ERROR(pub->Publish(batch));
//   std::optional<ObservationBatch> got = sub->Take(absl::Milliseconds(100));
//
// Subscribers come in two styles:
// - read style (CreateSubscriber): the application calls Take(timeout) /
//   TakeAll() from its own thread (a waitset-style read);
// - callback style (CreateCallbackSubscriber): the callback runs on a thread
//   of the backend (inproc and the DDS backends: one delivery thread per
//   subscriber, fed by the middleware's listener through a queue). A
//   callback must be short: hand the sample to a queue or swap a pointer;
//   never block on another topic, never call Stop()/destroy the bus from it.
//   An exception thrown by a callback is caught, logged and counted
//   (callback_errors); it never crosses threads.
// Every received sample is validated (Message::Validate) before delivery:
// bad samples are counted as rejected and never delivered.
//
// Lifetime and shutdown: Publisher/Subscriber handles may outlive their
// Bus. Bus::Stop() (also run by the destructor) closes every endpoint the bus
// created: samples queued but not yet delivered are DISCARDED; a callback
// already running finishes (Stop waits for it) and none starts afterwards;
// a Publish blocked on back-pressure returns Cancelled, later Publish calls
// return Cancelled; Take returns nullopt at once. Destroying a Subscriber
// handle does the same for that subscriber.
//
// Thread safety: a Bus and its endpoints may be used from any thread.
// Publish is thread-safe; samples of one publisher arrive in the order of
// its Publish calls (calls from several threads are ordered by the calls).
#pragma once

#include <atomic>
#include <cstdint>
#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/strings/string_view.h"
#include "absl/time/time.h"
#include "libs/core/status.h"
#include "libs/transport/messages.h"
#include "libs/transport/qos.h"

namespace cosafe::transport {

// Default topic names of the data flow (DESIGN.md). Topic names are
// [A-Za-z][A-Za-z0-9_]* (valid for both DDS vendors).
inline constexpr absl::string_view kObservationTopic = "cosafe_observation";
inline constexpr absl::string_view kNominalActionTopic = "cosafe_nominal_action";
inline constexpr absl::string_view kActionTopic = "cosafe_action";
inline constexpr absl::string_view kTransitionTopic = "cosafe_transition";
inline constexpr absl::string_view kPolicyUpdateTopic = "cosafe_policy_update";
inline constexpr absl::string_view kLimbStateTopic = "cosafe_limb_state";
inline constexpr absl::string_view kLimbCommandTopic = "cosafe_limb_command";

struct BusOptions {
  // inproc: buses with the same domain id in one process see each other's
  // topics (like DDS participants on one domain). DDS: the domain id.
  int domain_id = 0;                      // >= 0; default 0
  std::string participant_name = "cosafe";  // for logs and DDS discovery
  std::string profile_path;               // DDS profile file (empty = built-in loopback); inproc ignores it
  std::string security_dir;  // DDS Security: directory made by deploy/security/make-dds-security.sh ("" = off); inproc ignores it
  std::string security_role;
};

struct PublisherStats {
  uint64_t published = 0;  // Publish calls that returned OK
  uint64_t timeouts = 0;   // Publish calls that returned DeadlineExceeded (back-pressure)
  uint64_t cancelled = 0;  // Publish calls refused or interrupted by shutdown
};

struct SubscriberStats {
  uint64_t received = 0;         // samples that reached this subscriber (any outcome)
  uint64_t delivered = 0;        // handed to the application (Take or callback)
  uint64_t dropped = 0;          // discarded by QoS (keep-last replacement, best-effort full queue)
  uint64_t rejected = 0;         // failed Validate(): never delivered
  uint64_t filtered = 0;         // refused by SubscriberOptions' run_id / env_id filters
  uint64_t callback_errors = 0;  // callback threw (sample counted as delivered)
};

struct SubscriberOptions {
  std::string run_id_filter;  // non-empty: deliver only samples of this run
  // Set: deliver only samples of this env_id (types that carry one; others
  // always pass). Filtered samples never occupy the subscriber's queue, so
  // one env-sim's actions cannot back-pressure another's (several env-sims
  // share a run's Action topic). Default: every env_id.
  std::optional<uint32_t> env_id_filter;

  // Whether `sample` (of `type`) passes both filters.
  bool Accepts(MessageType type, const void* sample) const;
};

// ---- Backend-facing, type-erased layer -------------------------------------
// A backend implements Bus::CreateErasedPublisher/Subscriber; samples cross
// it as std::shared_ptr<void> pointing at the struct of `type`. A sample
// given to Publish is shared, never modified, by the backend and every
// subscriber until the last reference drops.

struct TopicSpec {
  std::string name;
  MessageType type = MessageType::kObservationBatch;
  QosProfile qos;
};

struct ReaderSpec {
  TopicSpec topic;
  SubscriberOptions options;
  // Empty: read style. Else called with a pointer to the struct of topic.type.
  std::function<void(const void* sample)> callback;
};

class ErasedPublisher {
 public:
  virtual ~ErasedPublisher() = default;
  virtual absl::Status Publish(std::shared_ptr<void> sample) = 0;
  virtual PublisherStats stats() const = 0;
  // Subscribers currently matched (compatible QoS).
  virtual int matched_subscribers() const = 0;
};

class ErasedSubscriber {
 public:
  virtual ~ErasedSubscriber() = default;
  // Waits up to `timeout` (absl::InfiniteDuration() allowed) for a sample;
  // nullptr on timeout, after shutdown, or for a callback-style subscriber.
  virtual std::shared_ptr<void> Take(absl::Duration timeout) = 0;
  // Every queued sample, up to max_samples, without waiting.
  virtual std::vector<std::shared_ptr<void>> TakeAll(size_t max_samples) = 0;
  virtual SubscriberStats stats() const = 0;
  // Publishers currently matched (compatible QoS). DDS counts a publisher
  // of a process that died as matched until its lease expires.
  virtual int matched_publishers() const = 0;
};

// InvalidArgument unless `name` is a valid topic name.
absl::Status ValidateTopicName(absl::string_view name);

// ---- Typed endpoints --------------------------------------------------------

template <Message T>
class Publisher {
 public:
  explicit Publisher(std::unique_ptr<ErasedPublisher> impl, std::string topic)
      : impl_(std::move(impl)), topic_(std::move(topic)) {}

  // OK once every matched subscriber has the sample or dropped it by its QoS.
  // DeadlineExceeded: a reliable keep-all subscriber's queue stayed full for
  // max_blocking_time (the sample reached the subscribers that had room; a
  // retry may duplicate it for them). Cancelled: the bus was stopped.
  // The sample is not validated here: subscribers validate.
  absl::Status Publish(const T& sample) { return impl_->Publish(std::make_shared<T>(sample)); }
  absl::Status Publish(T&& sample) { return impl_->Publish(std::make_shared<T>(std::move(sample))); }
  // Zero-copy: the bus shares `sample`; the caller must not modify it after.
  absl::Status Publish(std::shared_ptr<T> sample) { return impl_->Publish(std::move(sample)); }

  PublisherStats stats() const { return impl_->stats(); }
  int matched_subscribers() const { return impl_->matched_subscribers(); }
  const std::string& topic() const { return topic_; }

 private:
  std::unique_ptr<ErasedPublisher> impl_;
  std::string topic_;
};

template <Message T>
class Subscriber {
 public:
  explicit Subscriber(std::unique_ptr<ErasedSubscriber> impl, std::string topic)
      : impl_(std::move(impl)), topic_(std::move(topic)) {}

  // The next sample, waiting up to `timeout` (zero = poll); nullopt on
  // timeout or after shutdown. Read-style subscribers only.
  std::optional<T> Take(absl::Duration timeout) {
    std::shared_ptr<void> p = impl_->Take(timeout);
    if (p == nullptr) return std::nullopt;
    return Unwrap(std::static_pointer_cast<T>(std::move(p)));
  }
  // The same without a copy (the sample may be shared with other subscribers).
  std::shared_ptr<const T> TakeShared(absl::Duration timeout) {
    return std::static_pointer_cast<const T>(impl_->Take(timeout));
  }
  // Every queued sample (up to max_samples), without waiting.
  std::vector<T> TakeAll(size_t max_samples = std::numeric_limits<size_t>::max()) {
    std::vector<std::shared_ptr<void>> ps = impl_->TakeAll(max_samples);
    std::vector<T> out;
    out.reserve(ps.size());
    for (auto& p : ps) out.push_back(Unwrap(std::static_pointer_cast<T>(std::move(p))));
    return out;
  }

  SubscriberStats stats() const { return impl_->stats(); }
  int matched_publishers() const { return impl_->matched_publishers(); }
  const std::string& topic() const { return topic_; }

 private:
  // Moves out when this is the last reference (no other subscriber shares
  // the sample), else copies. The acquire fence pairs with the release
  // decrement of the other owners (correct by the memory model, but
  // ThreadSanitizer does not model fences, so under TSan it always copies).
  static T Unwrap(std::shared_ptr<T> p) {
#if !defined(__SANITIZE_THREAD__)
    if (p.use_count() == 1) {
      std::atomic_thread_fence(std::memory_order_acquire);
      return std::move(*p);
    }
#endif
    return *p;
  }

  std::unique_ptr<ErasedSubscriber> impl_;
  std::string topic_;
};

template <Message T>
using Callback = std::function<void(const T&)>;

// ---- The bus ----------------------------------------------------------------

class Bus {
 public:
  virtual ~Bus() = default;

  virtual absl::string_view backend_name() const = 0;
  // Closes every endpoint created by this bus (see the file comment).
  // Idempotent; must not be called from a callback of this bus.
  virtual void Stop() = 0;

  // A publisher of T on `topic`. InvalidArgument: bad topic name, invalid
  // QoS, or the topic already carries another type on this bus/domain.
  // FailedPrecondition: the bus was stopped.
  template <Message T>
  absl::StatusOr<std::unique_ptr<Publisher<T>>> CreatePublisher(absl::string_view topic,
                                                                 const QosProfile& qos) {
    COSAFE_RETURN_IF_ERROR(ValidateSpec(topic, qos));
    TopicSpec spec{std::string(topic), T::kType, qos};
    COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<ErasedPublisher> impl, CreateErasedPublisher(spec));
    return std::make_unique<Publisher<T>>(std::move(impl), std::string(topic));
  }
  template <Message T>
  absl::StatusOr<std::unique_ptr<Publisher<T>>> CreatePublisher(absl::string_view topic,
                                                                 absl::string_view qos_name) {
    COSAFE_ASSIGN_OR_RETURN(QosProfile qos, QosProfileByName(qos_name));
    return CreatePublisher<T>(topic, qos);
  }

  // A read-style subscriber (Take / TakeAll).
  // (GCC 12 at -O3 reports a false -Wmaybe-uninitialized for the
  // std::string inside the aggregate-initialised ReaderSpec.)
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif
  template <Message T>
  absl::StatusOr<std::unique_ptr<Subscriber<T>>> CreateSubscriber(
      absl::string_view topic, const QosProfile& qos, const SubscriberOptions& options = {}) {
    COSAFE_RETURN_IF_ERROR(ValidateSpec(topic, qos));
    ReaderSpec spec{{std::string(topic), T::kType, qos}, options, nullptr};
    COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<ErasedSubscriber> impl, CreateErasedSubscriber(spec));
    return std::make_unique<Subscriber<T>>(std::move(impl), std::string(topic));
  }
  template <Message T>
  absl::StatusOr<std::unique_ptr<Subscriber<T>>> CreateSubscriber(
      absl::string_view topic, absl::string_view qos_name, const SubscriberOptions& options = {}) {
    COSAFE_ASSIGN_OR_RETURN(QosProfile qos, QosProfileByName(qos_name));
    return CreateSubscriber<T>(topic, qos, options);
  }

  // A callback-style subscriber; `callback` runs on a backend thread. Keep
  // the returned handle alive as long as callbacks are wanted.
  template <Message T>
  absl::StatusOr<std::unique_ptr<Subscriber<T>>> CreateCallbackSubscriber(
      absl::string_view topic, const QosProfile& qos, Callback<T> callback,
      const SubscriberOptions& options = {}) {
    COSAFE_RETURN_IF_ERROR(ValidateSpec(topic, qos));
    if (!callback) return absl::InvalidArgumentError("callback must not be empty");
    ReaderSpec spec{{std::string(topic), T::kType, qos}, options,
                    [cb = std::move(callback)](const void* p) { cb(*static_cast<const T*>(p)); }};
    COSAFE_ASSIGN_OR_RETURN(std::unique_ptr<ErasedSubscriber> impl, CreateErasedSubscriber(spec));
    return std::make_unique<Subscriber<T>>(std::move(impl), std::string(topic));
  }
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic pop
#endif
  template <Message T>
  absl::StatusOr<std::unique_ptr<Subscriber<T>>> CreateCallbackSubscriber(
      absl::string_view topic, absl::string_view qos_name, Callback<T> callback,
      const SubscriberOptions& options = {}) {
    COSAFE_ASSIGN_OR_RETURN(QosProfile qos, QosProfileByName(qos_name));
    return CreateCallbackSubscriber<T>(topic, qos, std::move(callback), options);
  }

  // Backend hooks (spec already validated by the typed front end).
  virtual absl::StatusOr<std::unique_ptr<ErasedPublisher>> CreateErasedPublisher(
      const TopicSpec& spec) = 0;
  virtual absl::StatusOr<std::unique_ptr<ErasedSubscriber>> CreateErasedSubscriber(
      const ReaderSpec& spec) = 0;

 private:
  static absl::Status ValidateSpec(absl::string_view topic, const QosProfile& qos);
};

// ---- Backend registry -------------------------------------------------------

using BusFactory = std::function<absl::StatusOr<std::unique_ptr<Bus>>(const BusOptions&)>;

// Registers a backend under `name` ("fastdds", "cyclonedds"); AlreadyExists
// if taken, InvalidArgument for an empty name or factory. "inproc" is
// always registered. Backends in other libraries register from an explicit
// function their binaries call (static initialisers in static libraries are
// dropped by the linker).
absl::Status RegisterBusBackend(absl::string_view name, BusFactory factory);

// Names of the registered backends, sorted.
std::vector<std::string> BusBackendNames();

// A bus of the named backend. InvalidArgument for an unregistered name (the
// message lists the registered ones) or bad options.
absl::StatusOr<std::unique_ptr<Bus>> CreateBus(absl::string_view backend,
                                               const BusOptions& options = {});

}  // namespace cosafe::transport
