// libFuzzer target: a received Fast DDS sample, from its serialised payload
// to the library struct the bus delivers (libs/transport/fastdds). Byte 0
// selects the message type (dds_sample_input.h), the rest is the payload.
// For that type the target does what a subscriber's TypedReader does:
//   1. the registered TopicDataType's deserialize (KeyedPubSubType over
//      the fastddsgen type: encapsulation header, Fast CDR), as
//      DataReader::take_next_sample calls it;
//   2. its getKey (the reader side computes instance handles too);
//   3. FromWire, then Validate() on the result (fastdds_bus.cc);
//   4. for an accepted sample: ToWire, serialize, deserialize, FromWire
//      again must give a valid sample that serialises to the same bytes.
// Aborts on a broken invariant; crashes, leaks and UB are reported by the
// sanitizers.
//
// Known bug (crash-bool_byte_2_uncaught_bad_param): the generated deserialize catches
// only NotEnoughMemoryException, so a payload with a boolean byte other
// than 0/1 throws eprosima::fastcdr::exception::BadParamException out of
// deserialize (and of take_next_sample, which does not catch either). By
// default the target counts that exception and goes on so that the run
// explores the rest; with COSAFE_FUZZ_STRICT=1 it lets it escape (abort).
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>

#include "fastcdr/exceptions/BadParamException.h"
#include "fastrtps/rtps/common/SerializedPayload.h"
#include "libs/transport/fastdds/fastdds_convert.h"
#include "libs/transport/messages.h"
#include "tests/fuzz/dds_sample_input.h"

namespace cosafe::fuzz {
namespace {

namespace fb = ::cosafe::transport::fastdds_backend;
using eprosima::fastrtps::rtps::SerializedPayload_t;

void Check(bool ok) {
  if (!ok) std::abort();
}

uint64_t bad_param_exceptions = 0;

// The deserialize a DataReader calls; false when Fast CDR rejects it.
template <typename T>
bool Deserialize(typename fb::WireOf<T>::PubSub& type, SerializedPayload_t& payload,
                 typename fb::WireOf<T>::Wire& wire) {
  if (Strict()) return type.deserialize(&payload, &wire);
  try {
    return type.deserialize(&payload, &wire);
  } catch (const eprosima::fastcdr::exception::BadParamException&) {
    if (bad_param_exceptions++ == 0) {
      std::fprintf(stderr,
                   "fastdds_sample_fuzz: known bug: BadParamException escaped deserialize "
                   "(counted; COSAFE_FUZZ_STRICT=1 aborts)\n");
    }
    return false;
  }
}

// (SerializedPayload_t owns a raw buffer and copies shallowly: filled in
// place, never returned.)
template <typename T>
void Serialize(typename fb::WireOf<T>::PubSub& type, typename fb::WireOf<T>::Wire& wire,
               SerializedPayload_t* payload) {
  payload->reserve(type.getSerializedSizeProvider(&wire)());
  Check(type.serialize(&wire, payload));
}

template <typename T>
void FuzzType(const uint8_t* data, size_t size) {
  using Wire = typename fb::WireOf<T>::Wire;
  static auto* type = new typename fb::WireOf<T>::PubSub();

  SerializedPayload_t payload(static_cast<uint32_t>(size));
  if (size > 0) std::memcpy(payload.data, data, size);
  payload.length = static_cast<uint32_t>(size);
  Wire wire;
  if (!Deserialize<T>(*type, payload, wire)) return;
  eprosima::fastrtps::rtps::InstanceHandle_t handle;
  Check(type->getKey(&wire, &handle));

  T sample;
  if (!fb::FromWire(wire, sample).ok() || !sample.Validate().ok()) return;

  Wire out;
  fb::ToWire(sample, out);
  SerializedPayload_t first;
  Serialize<T>(*type, out, &first);
  Wire back;
  Check(type->deserialize(&first, &back));
  T again;
  Check(fb::FromWire(back, again).ok());
  Check(again.Validate().ok());
  Wire out2;
  fb::ToWire(again, out2);
  SerializedPayload_t second;
  Serialize<T>(*type, out2, &second);
  Check(first.length == second.length && std::memcmp(first.data, second.data, first.length) == 0);
}

}  // namespace
}  // namespace cosafe::fuzz

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  namespace fz = ::cosafe::fuzz;
  if (size < 1) return 0;
  const auto type = static_cast<cosafe::transport::MessageType>(data[0] % fz::kMessageTypeCount);
  cosafe::transport::VisitMessageType(type, [&](auto tag) {
    fz::FuzzType<typename decltype(tag)::type>(data + 1, size - 1);
  });
  return 0;
}
