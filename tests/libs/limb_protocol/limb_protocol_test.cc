#include "libs/limb_protocol/limb_protocol.h"

#include <gtest/gtest.h>

#include <array>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <random>
#include <set>
#include <vector>

namespace {

using Bytes = std::vector<uint8_t>;

constexpr std::array<uint8_t, 6> kTypes = {LIMB_MSG_HELLO,  LIMB_MSG_DEVICE_INFO,
                                           LIMB_MSG_SENSOR, LIMB_MSG_COMMAND,
                                           LIMB_MSG_STATUS, LIMB_MSG_HEARTBEAT};

// Bit-serial CRC-16/CCITT-FALSE: shifts the message in one bit at a time
// (MSB first) instead of xoring whole bytes into the register.
uint16_t RefCrc(const Bytes& data) {
  uint16_t crc = 0xFFFF;
  for (uint8_t byte : data) {
    for (int bit = 7; bit >= 0; --bit) {
      const bool top = ((crc >> 15) & 1) != ((byte >> bit) & 1);
      crc = static_cast<uint16_t>(crc << 1);
      if (top) crc ^= 0x1021;
    }
  }
  return crc;
}

// COBS by its definition: append a zero, cut into chunks that are either up
// to 253 non-zero bytes and a zero, or 254 non-zero bytes; each chunk becomes
// its length code (non-zero bytes + 1) and its non-zero bytes.
Bytes RefCobsEncode(const Bytes& in) {
  Bytes data = in;
  data.push_back(0);
  Bytes out;
  size_t i = 0;
  while (i < data.size()) {
    size_t run = 0;
    while (i + run < data.size() && data[i + run] != 0 && run < 254) ++run;
    out.push_back(static_cast<uint8_t>(run + 1));
    out.insert(out.end(), data.begin() + static_cast<std::ptrdiff_t>(i),
               data.begin() + static_cast<std::ptrdiff_t>(i + run));
    i += run;
    if (run < 254) ++i;  // the chunk's zero
  }
  return out;
}

Bytes RefCobsDecode(const Bytes& in) {
  Bytes out;
  size_t i = 0;
  while (i < in.size()) {
    const size_t code = in[i++];
    for (size_t k = 1; k < code; ++k) out.push_back(in.at(i++));
    if (code != 0xFF && i < in.size()) out.push_back(0);
  }
  return out;
}

void Put(Bytes& b, uint64_t v, int size) {
  for (int k = 0; k < size; ++k) b.push_back(static_cast<uint8_t>(v >> (8 * k)));
}

// The payload written out field by field from the header's description.
Bytes RefPayload(const LimbMessage& m) {
  Bytes b;
  switch (m.type) {
    case LIMB_MSG_HELLO: Put(b, m.body.hello.nonce, 4); break;
    case LIMB_MSG_DEVICE_INFO: {
      const auto& d = m.body.device_info;
      Put(b, d.fw_major, 1);
      Put(b, d.fw_minor, 1);
      Put(b, d.fw_patch, 1);
      Put(b, d.protocol_version, 1);
      Put(b, d.nonce, 4);
      Put(b, d.device_id, 4);
      Put(b, d.sensor_period_ms, 2);
      Put(b, d.command_timeout_ms, 2);
      Put(b, d.max_duty_permille, 2);
      Put(b, d.max_on_time_100ms, 2);
      Put(b, d.reset_cause, 1);
      break;
    }
    case LIMB_MSG_SENSOR: {
      const auto& s = m.body.sensor;
      Put(b, s.device_time_ms, 4);
      Put(b, static_cast<uint32_t>(s.theta_x_mdeg), 4);
      Put(b, static_cast<uint32_t>(s.theta_y_mdeg), 4);
      Put(b, s.sensor_status, 1);
      break;
    }
    case LIMB_MSG_COMMAND:
      for (uint16_t d : m.body.command.duty_permille) Put(b, d, 2);
      Put(b, m.body.command.timeout_ms, 2);
      break;
    case LIMB_MSG_STATUS: {
      const auto& s = m.body.status;
      Put(b, s.device_time_ms, 4);
      for (uint16_t d : s.duty_permille) Put(b, d, 2);
      for (uint16_t t : s.on_time_100ms) Put(b, t, 2);
      Put(b, s.fault_flags, 2);
      Put(b, s.last_command_seq, 2);
      Put(b, s.rx_rejected, 2);
      break;
    }
    case LIMB_MSG_HEARTBEAT: Put(b, m.body.heartbeat.host_time_ms, 4); break;
    default: break;
  }
  return b;
}

// version, type, seq, payload, CRC: a packet built without the library.
Bytes RefPacket(uint8_t version, uint8_t type, uint16_t seq, const Bytes& payload) {
  Bytes p;
  p.reserve(kLimbMaxPacket + payload.size());
  Put(p, version, 1);
  Put(p, type, 1);
  Put(p, seq, 2);
  for (uint8_t b : payload) p.push_back(b);
  Put(p, RefCrc(p), 2);
  return p;
}

Bytes RefFrame(const Bytes& packet) {
  Bytes f = RefCobsEncode(packet);
  f.push_back(0);
  return f;
}

bool Equal(const LimbMessage& a, const LimbMessage& b) {
  if (a.type != b.type || a.seq != b.seq) return false;
  switch (a.type) {
    case LIMB_MSG_HELLO: return a.body.hello.nonce == b.body.hello.nonce;
    case LIMB_MSG_DEVICE_INFO: {
      const auto &x = a.body.device_info, &y = b.body.device_info;
      return x.fw_major == y.fw_major && x.fw_minor == y.fw_minor && x.fw_patch == y.fw_patch &&
             x.protocol_version == y.protocol_version && x.nonce == y.nonce &&
             x.device_id == y.device_id && x.sensor_period_ms == y.sensor_period_ms &&
             x.command_timeout_ms == y.command_timeout_ms &&
             x.max_duty_permille == y.max_duty_permille &&
             x.max_on_time_100ms == y.max_on_time_100ms && x.reset_cause == y.reset_cause;
    }
    case LIMB_MSG_SENSOR: {
      const auto &x = a.body.sensor, &y = b.body.sensor;
      return x.device_time_ms == y.device_time_ms && x.theta_x_mdeg == y.theta_x_mdeg &&
             x.theta_y_mdeg == y.theta_y_mdeg && x.sensor_status == y.sensor_status;
    }
    case LIMB_MSG_COMMAND: {
      const auto &x = a.body.command, &y = b.body.command;
      return std::memcmp(x.duty_permille, y.duty_permille, sizeof x.duty_permille) == 0 &&
             x.timeout_ms == y.timeout_ms;
    }
    case LIMB_MSG_STATUS: {
      const auto &x = a.body.status, &y = b.body.status;
      return x.device_time_ms == y.device_time_ms &&
             std::memcmp(x.duty_permille, y.duty_permille, sizeof x.duty_permille) == 0 &&
             std::memcmp(x.on_time_100ms, y.on_time_100ms, sizeof x.on_time_100ms) == 0 &&
             x.fault_flags == y.fault_flags && x.last_command_seq == y.last_command_seq &&
             x.rx_rejected == y.rx_rejected;
    }
    case LIMB_MSG_HEARTBEAT: return a.body.heartbeat.host_time_ms == b.body.heartbeat.host_time_ms;
    default: return false;
  }
}

class Random {
 public:
  explicit Random(uint32_t seed) : rng_(seed) {}
  uint32_t U32() { return rng_(); }
  uint32_t Below(uint32_t n) { return rng_() % n; }
  uint16_t U16() { return static_cast<uint16_t>(rng_()); }
  uint8_t U8() { return static_cast<uint8_t>(rng_()); }
  // Mostly in range, with the range's edges often.
  uint16_t Duty() {
    const uint32_t r = Below(4);
    return static_cast<uint16_t>(r == 0 ? 0 : r == 1 ? kLimbDutyFull : Below(kLimbDutyFull + 1));
  }
  uint16_t Timeout() { return static_cast<uint16_t>(1 + Below(65535)); }

 private:
  std::mt19937 rng_;
};

LimbMessage RandomMessage(Random& r, uint8_t type, uint16_t seq) {
  LimbMessage m;
  std::memset(&m, 0, sizeof m);
  m.type = type;
  m.seq = seq;
  switch (type) {
    case LIMB_MSG_HELLO: m.body.hello.nonce = r.U32(); break;
    case LIMB_MSG_DEVICE_INFO: {
      auto& d = m.body.device_info;
      d.fw_major = r.U8();
      d.fw_minor = r.U8();
      d.fw_patch = r.U8();
      d.protocol_version = r.U8();
      d.nonce = r.U32();
      d.device_id = r.U32();
      d.sensor_period_ms = r.U16();
      d.command_timeout_ms = r.Timeout();
      d.max_duty_permille = r.Duty();
      d.max_on_time_100ms = r.U16();
      d.reset_cause = static_cast<uint8_t>(r.Below(LIMB_RESET_UNKNOWN + 1));
      break;
    }
    case LIMB_MSG_SENSOR: {
      auto& s = m.body.sensor;
      s.device_time_ms = r.U32();
      s.theta_x_mdeg = static_cast<int32_t>(r.U32());
      s.theta_y_mdeg = static_cast<int32_t>(r.U32());
      s.sensor_status = static_cast<uint8_t>(r.Below(LIMB_SENSOR_BAD_DATA + 1));
      break;
    }
    case LIMB_MSG_COMMAND:
      for (auto& d : m.body.command.duty_permille) d = r.Duty();
      m.body.command.timeout_ms = r.Timeout();
      break;
    case LIMB_MSG_STATUS: {
      auto& s = m.body.status;
      s.device_time_ms = r.U32();
      for (auto& d : s.duty_permille) d = r.Duty();
      for (auto& t : s.on_time_100ms) t = r.U16();
      s.fault_flags = r.U16();
      s.last_command_seq = r.U16();
      s.rx_rejected = r.U16();
      break;
    }
    default: m.body.heartbeat.host_time_ms = r.U32(); break;
  }
  return m;
}

Bytes Encode(const LimbMessage& m) {
  Bytes out(kLimbMaxFrame);
  out.resize(LimbEncode(&m, out.data(), out.size()));
  return out;
}

struct Pushed {
  std::vector<LimbMessage> messages;
  std::vector<int> results;  // every non-zero return of LimbDecoderPush
};

Pushed PushAll(LimbDecoder& decoder, const Bytes& bytes) {
  Pushed p;
  for (uint8_t b : bytes) {
    LimbMessage m;
    const int r = LimbDecoderPush(&decoder, b, &m);
    if (r == 1) p.messages.push_back(m);
    if (r != 0) p.results.push_back(r);
  }
  return p;
}

TEST(LimbCrc, CheckValue) {
  const char* text = "123456789";
  EXPECT_EQ(LimbCrc16(reinterpret_cast<const uint8_t*>(text), 9), 0x29B1);
  EXPECT_EQ(LimbCrc16(nullptr, 0), 0xFFFF);
}

TEST(LimbCrc, MatchesBitSerialReference) {
  Random r(11);
  for (int n = 0; n < 300; ++n) {
    Bytes data(r.Below(301));
    for (auto& b : data) b = r.U8();
    ASSERT_EQ(LimbCrc16(data.data(), data.size()), RefCrc(data)) << "length " << data.size();
  }
}

// Random buffers of 0..300 bytes drawn from a few byte mixes (uniform,
// mostly zeros, no zeros at all for runs of 254 and more), plus the group
// edges 253/254/255/508/509 non-zero bytes.
std::vector<Bytes> CobsCases() {
  Random r(12);
  std::vector<Bytes> cases;
  for (size_t n : {253u, 254u, 255u, 508u, 509u}) cases.emplace_back(n, 0x5A);
  cases.push_back(Bytes(254, 0x11));
  cases.back().push_back(0);
  cases.push_back({0});
  cases.push_back({0, 0, 0});
  for (int n = 0; n < 2000; ++n) {
    Bytes data(r.Below(301));
    const uint32_t mix = r.Below(3);
    for (auto& b : data) {
      if (mix == 0) b = r.U8();
      if (mix == 1) b = r.Below(4) == 0 ? r.U8() : 0;
      if (mix == 2) b = static_cast<uint8_t>(1 + r.Below(255));
    }
    cases.push_back(data);
  }
  return cases;
}

TEST(LimbCobs, EncodeAndDecodeMatchReference) {
  for (const Bytes& data : CobsCases()) {
    const Bytes ref = RefCobsEncode(data);
    Bytes enc(data.size() + data.size() / 254 + 1);
    const size_t n = LimbCobsEncode(data.data(), data.size(), enc.data(), enc.size());
    enc.resize(n);
    ASSERT_EQ(enc, ref) << "length " << data.size();
    for (uint8_t b : enc) ASSERT_NE(b, 0);
    ASSERT_EQ(RefCobsDecode(ref), data);
    Bytes dec(data.size() + 1);
    const size_t m = LimbCobsDecode(enc.data(), enc.size(), dec.data(), dec.size());
    dec.resize(m);
    ASSERT_EQ(dec, data) << "length " << data.size();
    // One byte short of the room needed: refused.
    Bytes small(ref.size());
    ASSERT_EQ(LimbCobsEncode(data.data(), data.size(), small.data(), ref.size() - 1), 0u);
    if (!data.empty()) {
      ASSERT_EQ(LimbCobsDecode(enc.data(), enc.size(), dec.data(), data.size() - 1), 0u);
    }
  }
}

TEST(LimbCobs, DecodesFullGroupWithoutTrailingCode) {
  // 254 non-zero bytes may also end as 0xFF + data, without the final 0x01.
  Bytes data(254, 0x42);
  Bytes enc = {0xFF};
  enc.insert(enc.end(), data.begin(), data.end());
  Bytes dec(300);
  ASSERT_EQ(LimbCobsDecode(enc.data(), enc.size(), dec.data(), dec.size()), 254u);
  dec.resize(254);
  EXPECT_EQ(dec, data);
}

TEST(LimbCobs, RejectsMalformed) {
  Bytes out(16);
  const Bytes past_end = {0x05, 1, 2};
  EXPECT_EQ(LimbCobsDecode(past_end.data(), past_end.size(), out.data(), out.size()), 0u);
  const Bytes zero_inside = {0x03, 1, 0};
  EXPECT_EQ(LimbCobsDecode(zero_inside.data(), zero_inside.size(), out.data(), out.size()), 0u);
  const Bytes zero_code = {0x02, 1, 0, 0x01};
  EXPECT_EQ(LimbCobsDecode(zero_code.data(), zero_code.size(), out.data(), out.size()), 0u);
}

TEST(LimbProtocol, PayloadSizes) {
  EXPECT_EQ(LimbPayloadSize(LIMB_MSG_HELLO), 4);
  EXPECT_EQ(LimbPayloadSize(LIMB_MSG_DEVICE_INFO), 21);
  EXPECT_EQ(LimbPayloadSize(LIMB_MSG_SENSOR), 13);
  EXPECT_EQ(LimbPayloadSize(LIMB_MSG_COMMAND), 10);
  EXPECT_EQ(LimbPayloadSize(LIMB_MSG_STATUS), 26);
  EXPECT_EQ(LimbPayloadSize(LIMB_MSG_HEARTBEAT), 4);
  int known = 0;
  for (int t = 0; t < 256; ++t) {
    const int size = LimbPayloadSize(static_cast<uint8_t>(t));
    if (size >= 0) {
      ++known;
      EXPECT_LE(size, kLimbMaxPayload);
    } else {
      EXPECT_EQ(size, -1);
    }
  }
  EXPECT_EQ(known, 6);
}

TEST(LimbProtocol, EveryTypeRoundTripsWithTheDocumentedLayout) {
  Random r(13);
  for (uint8_t type : kTypes) {
    for (int n = 0; n < 1000; ++n) {
      const LimbMessage sent = RandomMessage(r, type, r.U16());
      const Bytes frame = Encode(sent);
      ASSERT_FALSE(frame.empty()) << "type " << int{type};
      ASSERT_LE(frame.size(), size_t{kLimbMaxFrame});
      ASSERT_EQ(frame, RefFrame(RefPacket(kLimbProtocolVersion, type, sent.seq, RefPayload(sent))));
      LimbDecoder decoder;
      LimbDecoderInit(&decoder);
      const Pushed got = PushAll(decoder, frame);
      ASSERT_EQ(got.messages.size(), 1u);
      ASSERT_TRUE(Equal(got.messages[0], sent)) << "type " << int{type};
      EXPECT_EQ(decoder.frames_ok, 1u);
      EXPECT_EQ(decoder.rejected, 0u);
    }
  }
}

TEST(LimbProtocol, EncodeRefusesInvalidMessagesAndSmallBuffers) {
  Random r(14);
  std::vector<LimbMessage> bad;
  auto add = [&](uint8_t type, auto&& spoil) {
    LimbMessage m = RandomMessage(r, type, 1);
    spoil(m);
    bad.push_back(m);
  };
  add(LIMB_MSG_COMMAND, [](LimbMessage& m) { m.body.command.duty_permille[2] = 1001; });
  add(LIMB_MSG_COMMAND, [](LimbMessage& m) { m.body.command.timeout_ms = 0; });
  add(LIMB_MSG_STATUS, [](LimbMessage& m) { m.body.status.duty_permille[3] = 0xFFFF; });
  add(LIMB_MSG_SENSOR, [](LimbMessage& m) { m.body.sensor.sensor_status = 3; });
  add(LIMB_MSG_DEVICE_INFO, [](LimbMessage& m) { m.body.device_info.reset_cause = 5; });
  add(LIMB_MSG_DEVICE_INFO, [](LimbMessage& m) { m.body.device_info.max_duty_permille = 1001; });
  add(LIMB_MSG_DEVICE_INFO, [](LimbMessage& m) { m.body.device_info.command_timeout_ms = 0; });
  add(LIMB_MSG_HELLO, [](LimbMessage& m) { m.type = 0x7F; });
  Bytes out(kLimbMaxFrame);
  for (const LimbMessage& m : bad) EXPECT_EQ(LimbEncode(&m, out.data(), out.size()), 0u);
  for (uint8_t type : kTypes) {
    const LimbMessage m = RandomMessage(r, type, 2);
    const size_t n = Encode(m).size();
    EXPECT_EQ(LimbEncode(&m, out.data(), n - 1), 0u);
    EXPECT_EQ(LimbEncode(&m, out.data(), n), n);
  }
}

TEST(LimbProtocol, EverySingleBitFlipIsRejected) {
  Random r(15);
  for (uint8_t type : kTypes) {
    for (int n = 0; n < 100; ++n) {
      const Bytes frame = Encode(RandomMessage(r, type, r.U16()));
      for (size_t bit = 0; bit < 8 * frame.size(); ++bit) {
        Bytes flipped = frame;
        flipped[bit / 8] = static_cast<uint8_t>(flipped[bit / 8] ^ (1u << (bit % 8)));
        flipped.push_back(0);  // ends the frame when the delimiter was hit
        LimbDecoder decoder;
        LimbDecoderInit(&decoder);
        const Pushed got = PushAll(decoder, flipped);
        ASSERT_TRUE(got.messages.empty()) << "type " << int{type} << " bit " << bit;
        ASSERT_GE(decoder.rejected, 1u);
        ASSERT_EQ(decoder.frames_ok, 0u);
      }
    }
  }
}

// Sends `frame` through a fresh decoder, and its packet through
// LimbParsePacket: both give `result`, the decoder counts it once.
void ExpectRejected(const Bytes& frame, int result, uint32_t LimbDecoder::*counter) {
  LimbDecoder decoder;
  LimbDecoderInit(&decoder);
  const Pushed got = PushAll(decoder, frame);
  ASSERT_EQ(got.results, std::vector<int>{result});
  EXPECT_EQ(decoder.*counter, 1u);
  EXPECT_EQ(decoder.rejected, 1u);
  EXPECT_EQ(decoder.frames_ok, 0u);
  if (result != LIMB_ERR_COBS) {
    const Bytes packet = RefCobsDecode(Bytes(frame.begin(), frame.end() - 1));
    LimbMessage m;
    EXPECT_EQ(LimbParsePacket(packet.data(), packet.size(), &m), result);
  }
}

TEST(LimbProtocol, RejectsWithTheReasonAndCountsIt) {
  Random r(16);
  const LimbMessage cmd = RandomMessage(r, LIMB_MSG_COMMAND, 7);
  const Bytes payload = RefPayload(cmd);
  ExpectRejected(RefFrame(RefPacket(2, LIMB_MSG_COMMAND, 7, payload)), LIMB_ERR_VERSION,
                 &LimbDecoder::version_errors);
  ExpectRejected(RefFrame(RefPacket(0, LIMB_MSG_COMMAND, 7, payload)), LIMB_ERR_VERSION,
                 &LimbDecoder::version_errors);
  for (uint8_t type : {0x00, 0x03, 0x7F, 0xFF}) {
    ExpectRejected(RefFrame(RefPacket(kLimbProtocolVersion, type, 7, payload)), LIMB_ERR_TYPE,
                   &LimbDecoder::type_errors);
  }
  Bytes longer = payload;
  longer.push_back(0);
  ExpectRejected(RefFrame(RefPacket(kLimbProtocolVersion, LIMB_MSG_COMMAND, 7, longer)),
                 LIMB_ERR_LENGTH, &LimbDecoder::length_errors);
  const Bytes shorter(payload.begin(), payload.end() - 1);
  ExpectRejected(RefFrame(RefPacket(kLimbProtocolVersion, LIMB_MSG_COMMAND, 7, shorter)),
                 LIMB_ERR_LENGTH, &LimbDecoder::length_errors);
  ExpectRejected(RefFrame(RefPacket(kLimbProtocolVersion, LIMB_MSG_HEARTBEAT, 7, payload)),
                 LIMB_ERR_LENGTH, &LimbDecoder::length_errors);
  ExpectRejected(RefFrame({1, 2, 3, 4, 5}), LIMB_ERR_LENGTH, &LimbDecoder::length_errors);
  Bytes bad_crc = RefPacket(kLimbProtocolVersion, LIMB_MSG_COMMAND, 7, payload);
  bad_crc.back() ^= 0x80;
  ExpectRejected(RefFrame(bad_crc), LIMB_ERR_CRC, &LimbDecoder::crc_errors);
  ExpectRejected({0x09, 1, 2, 3, 0}, LIMB_ERR_COBS, &LimbDecoder::cobs_errors);

  // Each field out of range, in a packet that is otherwise valid.
  struct Spoiled {
    uint8_t type;
    size_t offset;  // in the payload
    uint64_t value;
    int size;
  };
  for (const Spoiled& s : {Spoiled{LIMB_MSG_COMMAND, 0, 1001, 2}, Spoiled{LIMB_MSG_COMMAND, 6, 65535, 2},
                           Spoiled{LIMB_MSG_COMMAND, 8, 0, 2}, Spoiled{LIMB_MSG_STATUS, 10, 1001, 2},
                           Spoiled{LIMB_MSG_SENSOR, 12, 3, 1}, Spoiled{LIMB_MSG_SENSOR, 12, 255, 1},
                           Spoiled{LIMB_MSG_DEVICE_INFO, 20, 5, 1},
                           Spoiled{LIMB_MSG_DEVICE_INFO, 14, 0, 2},
                           Spoiled{LIMB_MSG_DEVICE_INFO, 16, 1001, 2}}) {
    Bytes p = RefPayload(RandomMessage(r, s.type, 9));
    for (int k = 0; k < s.size; ++k) p[s.offset + static_cast<size_t>(k)] = static_cast<uint8_t>(s.value >> (8 * k));
    ExpectRejected(RefFrame(RefPacket(kLimbProtocolVersion, s.type, 9, p)), LIMB_ERR_RANGE,
                   &LimbDecoder::range_errors);
  }
}

TEST(LimbProtocol, OverflowDiscardsUntilTheNextDelimiter) {
  Random r(17);
  const LimbMessage a = RandomMessage(r, LIMB_MSG_STATUS, 1);
  const LimbMessage b = RandomMessage(r, LIMB_MSG_COMMAND, 2);
  Bytes garbage(1000);
  for (auto& g : garbage) g = static_cast<uint8_t>(1 + r.Below(255));

  // Garbage runs into frame a (its start cannot be found): a is lost with
  // it, the next frame decodes.
  Bytes stream = garbage;
  for (const Bytes& f : {Encode(a), Encode(b)}) stream.insert(stream.end(), f.begin(), f.end());
  LimbDecoder decoder;
  LimbDecoderInit(&decoder);
  Pushed got = PushAll(decoder, stream);
  ASSERT_EQ(got.messages.size(), 1u);
  EXPECT_TRUE(Equal(got.messages[0], b));
  EXPECT_EQ(got.results, (std::vector<int>{LIMB_ERR_OVERFLOW, 1}));
  EXPECT_EQ(decoder.overflows, 1u);
  EXPECT_EQ(decoder.rejected, 1u);

  // Garbage ended by a 0x00: the very next frame decodes.
  stream = garbage;
  stream.push_back(0);
  const Bytes fa = Encode(a);
  stream.insert(stream.end(), fa.begin(), fa.end());
  LimbDecoderInit(&decoder);
  got = PushAll(decoder, stream);
  ASSERT_EQ(got.messages.size(), 1u);
  EXPECT_TRUE(Equal(got.messages[0], a));
  EXPECT_EQ(decoder.overflows, 1u);

  // Consecutive delimiters are empty frames, neither accepted nor rejected.
  LimbDecoderInit(&decoder);
  got = PushAll(decoder, Bytes(10, 0));
  EXPECT_TRUE(got.results.empty());
}

TEST(LimbProtocol, LineNoiseLosesOnlyTouchedFramesAndNeverForgesOne) {
  constexpr int kFrames = 10000;
  Random r(18);
  std::vector<LimbMessage> sent;
  Bytes stream;
  std::vector<bool> touched(kFrames, false), delimiter_ok(kFrames, true);
  for (int i = 0; i < kFrames; ++i) {
    sent.push_back(RandomMessage(r, kTypes[r.Below(kTypes.size())], static_cast<uint16_t>(i)));
    Bytes f = Encode(sent.back());
    if (r.Below(10) == 0) {  // 10 % of the frames get 1..3 hits
      touched[static_cast<size_t>(i)] = true;
      for (uint32_t hits = 1 + r.Below(3); hits > 0; --hits) {
        const size_t at = r.Below(static_cast<uint32_t>(f.size()));
        switch (r.Below(3)) {
          case 0: f[at] = static_cast<uint8_t>(f[at] ^ (1 + r.Below(255))); break;
          case 1: f.insert(f.begin() + static_cast<std::ptrdiff_t>(at), r.U8()); break;
          default: f.erase(f.begin() + static_cast<std::ptrdiff_t>(at)); break;
        }
        if (f.empty()) break;
      }
      delimiter_ok[static_cast<size_t>(i)] = !f.empty() && f.back() == 0;
    }
    stream.insert(stream.end(), f.begin(), f.end());
  }
  LimbDecoder decoder;
  LimbDecoderInit(&decoder);
  const Pushed got = PushAll(decoder, stream);
  std::set<uint16_t> decoded;
  for (const LimbMessage& m : got.messages) {
    ASSERT_LT(m.seq, kFrames);
    ASSERT_TRUE(Equal(m, sent[m.seq])) << "forged message with seq " << m.seq;
    decoded.insert(m.seq);
  }
  int expected = 0;
  for (int i = 0; i < kFrames; ++i) {
    const auto u = static_cast<size_t>(i);
    if (!touched[u] && (i == 0 || delimiter_ok[u - 1])) {
      ++expected;
      EXPECT_TRUE(decoded.count(static_cast<uint16_t>(i))) << "untouched frame " << i << " lost";
    }
  }
  EXPECT_GT(decoder.rejected, 0u);
  EXPECT_EQ(decoder.frames_ok, got.messages.size());
  EXPECT_EQ(decoder.rejected, decoder.cobs_errors + decoder.length_errors + decoder.crc_errors +
                                  decoder.version_errors + decoder.type_errors +
                                  decoder.range_errors + decoder.overflows);
  std::printf("line noise: %d frames, %d untouched expected, %zu decoded, %u rejected "
              "(cobs %u length %u crc %u version %u type %u range %u overflow %u)\n",
              kFrames, expected, got.messages.size(), decoder.rejected, decoder.cobs_errors,
              decoder.length_errors, decoder.crc_errors, decoder.version_errors,
              decoder.type_errors, decoder.range_errors, decoder.overflows);
}

}  // namespace
