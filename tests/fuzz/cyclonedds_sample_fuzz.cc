// libFuzzer target: a received Cyclone DDS sample, from its serialised
// payload to the library struct the bus delivers (libs/transport/cyclonedds).
// Byte 0 selects the message type (dds_sample_input.h), the rest is the
// payload. For that type the target does what Cyclone and the subscriber
// do with a DATA submessage's payload:
//   1. the encapsulation header as serdata_default_from_ser reads it
//      (identifier: CDR or CDR2, either byte order, the only encodings of
//      an @final type; options: padding count), then dds_stream_normalize
//      over the CDR body with the type's ops (Cyclone's validation of
//      untrusted bytes);
//   2. dds_stream_read into a zeroed C sample (what dds_take hands over);
//   3. FromWire (WireOpsFor(type).read, as CycloneReader::Convert), then
//      Validate() on the result;
//   4. for an accepted sample: ToWire succeeds (it can be republished).
// XCDR2 payloads are skipped by default: see the known bug below.
// Aborts on a broken invariant; crashes, leaks and UB are reported by the
// sanitizers (Cyclone itself is not instrumented; its heap use is).
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <vector>

#include <sys/mman.h>
#include <unistd.h>

#include "dds/ddsi/ddsi_cdrstream.h"
#include "libs/transport/cyclonedds/cyclonedds_wire.h"
#include "libs/transport/messages.h"
#include "tests/fuzz/dds_sample_input.h"

namespace cosafe::fuzz {
namespace {

namespace cy = ::cosafe::transport::cyclonedds;

void Check(bool ok) {
  if (!ok) std::abort();
}

constexpr size_t kHeaderSize = 4;
constexpr uint32_t kPaddingMask = 3;  // DDS_CDR_HDR_PADDING_MASK

// Cyclone is not instrumented: an out-of-bounds access of its normaliser to
// the sample buffer would go unseen (or corrupt the heap later). The body
// is therefore copied to the end of a fixed arena followed by an
// inaccessible page, so that any access past it faults at once, on the
// input that caused it.
constexpr size_t kArenaBytes = size_t{1} << 20;
char* ArenaEnd() {
  static char* end = [] {
    const size_t page = static_cast<size_t>(sysconf(_SC_PAGESIZE));
    void* p = mmap(nullptr, kArenaBytes + page, PROT_READ | PROT_WRITE,
                   MAP_PRIVATE | MAP_ANONYMOUS, -1, 0);
    Check(p != MAP_FAILED);
    char* arena_end = static_cast<char*>(p) + kArenaBytes;
    Check(mprotect(arena_end, page, PROT_NONE) == 0);
    return arena_end;
  }();
  return end;
}

template <typename T>
void FuzzType(const uint8_t* data, size_t size) {
  using C = typename cy::WireType<T>::C;
  const dds_topic_descriptor_t* desc = cy::WireType<T>::Descriptor();
  if (size < kHeaderSize || size - kHeaderSize > (uint32_t{1} << 30)) return;

  // identifier and options are big-endian 16-bit fields on the wire.
  const unsigned identifier = (unsigned{data[0]} << 8) | data[1];
  const uint32_t pad = ((uint32_t{data[2]} << 8) | data[3]) & kPaddingMask;
  uint32_t xcdr_version = 0;
  switch (identifier) {
    case 0x0000:  // CDR_BE
    case 0x0001:  // CDR_LE
      xcdr_version = 1;
      break;
    case 0x0006:  // CDR2_BE
    case 0x0007:  // CDR2_LE
      // Known bug (crash-xcdr2_normalize_out_of_bounds_read): Cyclone DDS
      // 0.10.2's dds_stream_normalize_data reads past the end of some XCDR2
      // bodies (the guard page below catches it); stepped over unless
      // COSAFE_FUZZ_STRICT=1.
      if (!Strict()) return;
      xcdr_version = 2;
      break;
    default:
      return;
  }
  const bool little_endian = (identifier & 1U) != 0;
  const bool bswap = little_endian != (DDSRT_ENDIAN == DDSRT_LITTLE_ENDIAN);
  const auto body_size = static_cast<uint32_t>(size - kHeaderSize);
  if (body_size < pad) return;

  // Cyclone's serdata buffer is 8-byte aligned (so the body ends at most 7
  // bytes before the guard page); normalisation is in place.
  if (body_size > kArenaBytes - 8) return;
  char* body = ArenaEnd() - (size_t{body_size} + 7) / 8 * 8;
  if (body_size > 0) std::memcpy(body, data + kHeaderSize, body_size);
  uint32_t actual_size = 0;
  if (dds_stream_normalize_data(body, &actual_size, body_size - pad, bswap, xcdr_version,
                                desc->m_ops) == nullptr) {
    return;
  }

  C wire{};
  dds_istream_t is;
  dds_istream_init(&is, actual_size, body, xcdr_version);
  dds_stream_read(&is, reinterpret_cast<char*>(&wire), desc->m_ops);

  const absl::StatusOr<std::shared_ptr<void>> read = cy::WireOpsFor(T::kType).read(&wire);
  if (read.ok()) {
    const T& sample = *static_cast<const T*>(read->get());
    if (sample.Validate().ok()) {
      C out{};
      Check(cy::ToWire(sample, out).ok());
    }
  }
  dds_stream_free_sample(&wire, desc->m_ops);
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
