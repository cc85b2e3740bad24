// Conversion between the library's message structs (messages.h) and the
// types fastddsgen generates from idl/cosafe.idl, plus the TopicDataType
// each topic registers.
//
// ToWire copies a struct into its wire type: matrices column-major
// (ColumnMajorData) with their sizes in num_envs / *_dim, flags as
// booleans (any non-zero flag travels as TRUE: the wire cannot carry an
// invalid flag value). FromWire rebuilds the struct and fails with
// InvalidArgument naming the field when a sequence length disagrees with
// the sizes; it does not validate values (the subscriber calls Validate()).
//
// KeyedPubSubType replaces the generated getKey, which serialises into a
// fixed member buffer: that buffer is shared by every writer of the type in
// a participant (a data race when two threads publish the same type) and
// too small for a 256-character id (messages.h allows kMaxIdLength), which
// throws. This one serialises into a local zeroed buffer (grown when an id
// is longer than the IDL's estimate) and hashes it with MD5 exactly as the
// generated code and the DDS-RTPS key-hash rule do (every cosafe key may
// exceed 16 bytes), so instances match Cyclone DDS. The buffer must start
// zeroed: CDR skips alignment padding without writing it, so stale padding
// (the generated code keeps the previous key's bytes there) splits one
// instance into several, which showed up as reordered samples.
#pragma once

#include <cstdint>
#include <vector>

#include "absl/status/status.h"
#include "fastcdr/Cdr.h"
#include "fastcdr/FastBuffer.h"
#include "fastcdr/exceptions/Exception.h"
#include "fastcdr/exceptions/NotEnoughMemoryException.h"
#include "fastdds_gen/cosafePubSubTypes.h"
#include "fastrtps/utils/md5.h"
#include "libs/transport/messages.h"

namespace cosafe::transport::fastdds_backend {

template <typename GeneratedPubSub>
class KeyedPubSubType final : public GeneratedPubSub {
 public:
  using Wire = typename GeneratedPubSub::type;

  // A malformed remote sample (e.g. a boolean byte other than 0/1) makes
  // Fast CDR throw BadParamException, which the generated code does not
  // catch and Fast DDS would let unwind through its reader: refuse the
  // sample instead (take_next_sample then reports no data for it).
  bool deserialize(eprosima::fastrtps::rtps::SerializedPayload_t* payload, void* data) override {
    try {
      return GeneratedPubSub::deserialize(payload, data);
    } catch (const eprosima::fastcdr::exception::Exception&) {
      return false;
    }
  }

  bool getKey(void* data, eprosima::fastrtps::rtps::InstanceHandle_t* handle,
              bool /*force_md5*/ = false) override {
    const auto* sample = static_cast<const Wire*>(data);
    // A zeroed buffer: CDR alignment padding is skipped, not written, and
    // must hash as zeros (as in the generated code and the XTypes rule).
    size_t size = Wire::getKeyMaxCdrSerializedSize();
    for (int attempt = 0; attempt < 8; ++attempt, size *= 4) {
      std::vector<char> raw(size, 0);
      eprosima::fastcdr::FastBuffer buffer(raw.data(), raw.size());
      eprosima::fastcdr::Cdr ser(buffer, eprosima::fastcdr::Cdr::BIG_ENDIANNESS);
      try {
        sample->serializeKey(ser);
      } catch (const eprosima::fastcdr::exception::NotEnoughMemoryException&) {
        continue;  // an id longer than the IDL's 255-character estimate
      }
      MD5 md5;
      md5.init();
      md5.update(raw.data(), static_cast<MD5::size_type>(ser.getSerializedDataLength()));
      md5.finalize();
      for (int i = 0; i < 16; ++i) handle->value[i] = md5.digest[i];
      return true;
    }
    return false;
  }
};

// WireOf<T>::Wire is the generated type of library struct T and
// WireOf<T>::PubSub its (key-safe) TopicDataType.
template <typename T>
struct WireOf;

#define COSAFE_FASTDDS_WIRE(Struct)                               \
  template <>                                                     \
  struct WireOf<Struct> {                                         \
    using Wire = ::cosafe::Struct;                                \
    using PubSub = KeyedPubSubType<::cosafe::Struct##PubSubType>; \
  }
COSAFE_FASTDDS_WIRE(ObservationBatch);
COSAFE_FASTDDS_WIRE(NominalActionBatch);
COSAFE_FASTDDS_WIRE(ActionBatch);
COSAFE_FASTDDS_WIRE(TransitionBatch);
COSAFE_FASTDDS_WIRE(PolicyUpdate);
COSAFE_FASTDDS_WIRE(LimbState);
COSAFE_FASTDDS_WIRE(LimbCommand);
#undef COSAFE_FASTDDS_WIRE

void ToWire(const ObservationBatch& in, ::cosafe::ObservationBatch& out);
void ToWire(const NominalActionBatch& in, ::cosafe::NominalActionBatch& out);
void ToWire(const ActionBatch& in, ::cosafe::ActionBatch& out);
void ToWire(const TransitionBatch& in, ::cosafe::TransitionBatch& out);
void ToWire(const PolicyUpdate& in, ::cosafe::PolicyUpdate& out);
void ToWire(const LimbState& in, ::cosafe::LimbState& out);
void ToWire(const LimbCommand& in, ::cosafe::LimbCommand& out);

absl::Status FromWire(const ::cosafe::ObservationBatch& in, ObservationBatch& out);
absl::Status FromWire(const ::cosafe::NominalActionBatch& in, NominalActionBatch& out);
absl::Status FromWire(const ::cosafe::ActionBatch& in, ActionBatch& out);
absl::Status FromWire(const ::cosafe::TransitionBatch& in, TransitionBatch& out);
absl::Status FromWire(const ::cosafe::PolicyUpdate& in, PolicyUpdate& out);
absl::Status FromWire(const ::cosafe::LimbState& in, LimbState& out);
absl::Status FromWire(const ::cosafe::LimbCommand& in, LimbCommand& out);

}  // namespace cosafe::transport::fastdds_backend
