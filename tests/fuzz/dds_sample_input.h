// The input of the DDS sample fuzzers (tests/fuzz/*_sample_fuzz.cc): byte 0
// selects the MessageType (value % kMessageTypeCount), the rest is the
// serialised payload as it arrives in a DATA submessage (4-byte
// encapsulation header, then the CDR body).
#pragma once

#include "tests/fuzz/fuzz_strict.h"

namespace cosafe::fuzz {

inline constexpr int kMessageTypeCount = 7;

}  // namespace cosafe::fuzz
