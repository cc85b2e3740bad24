/* libFuzzer target for the limb protocol: arbitrary bytes through the
 * stream decoder, the packet parser (as they are, and with the CRC made
 * valid) and the COBS decoder. Aborts when an accepted message does not
 * re-encode to the bytes it came from, when the decoder and the parser
 * disagree, or when a COBS round trip changes the data. */
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include "libs/limb_protocol/limb_protocol.h"

#define kCobsMax 4096

static void Check(int ok) {
  if (!ok) abort();
}

/* An accepted message re-encodes to exactly `frame` (its COBS bytes, no
 * delimiter): packets have one layout, and short COBS blocks one encoding. */
static void CheckReencodes(const LimbMessage* msg, const uint8_t* frame, size_t len) {
  uint8_t out[kLimbMaxFrame], packet[kLimbMaxFrame];
  LimbMessage again;
  size_t n = LimbEncode(msg, out, sizeof out), p;
  Check(n >= 2 && n <= kLimbMaxFrame && out[n - 1] == 0);
  Check(n - 1 == len && memcmp(out, frame, len) == 0);
  p = LimbCobsDecode(out, n - 1, packet, sizeof packet);
  Check(p >= kLimbHeaderSize + kLimbCrcSize);
  Check(LimbCrc16(packet, p - kLimbCrcSize) == (packet[p - 2] | (packet[p - 1] << 8)));
  Check(LimbParsePacket(packet, p, &again) == LIMB_OK);
  Check(LimbEncode(&again, packet, sizeof packet) == n && memcmp(packet, out, n) == 0);
}

/* A parsed packet re-encodes to exactly its bytes. */
static void CheckPacketReencodes(const LimbMessage* msg, const uint8_t* packet, size_t len) {
  uint8_t out[kLimbMaxFrame], back[kLimbMaxFrame];
  size_t n = LimbEncode(msg, out, sizeof out);
  Check(n > 0);
  Check(LimbCobsDecode(out, n - 1, back, sizeof back) == len && memcmp(back, packet, len) == 0);
}

int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static uint8_t decoded[kCobsMax], encoded[kCobsMax + kCobsMax / 254 + 2], again[kCobsMax];
  LimbDecoder decoder;
  LimbMessage msg;
  size_t i, start = 0, n;
  uint32_t results = 0;

  LimbDecoderInit(&decoder);
  for (i = 0; i < size; ++i) {
    int r = LimbDecoderPush(&decoder, data[i], &msg);
    if (r == 1) CheckReencodes(&msg, data + start, i - start);
    if (r != 0) ++results;
    Check(r <= 1 && r >= LIMB_ERR_OVERFLOW);
    if (data[i] == 0) start = i + 1;
  }
  Check(decoder.frames_ok + decoder.rejected == results);
  Check(decoder.rejected == decoder.cobs_errors + decoder.length_errors + decoder.crc_errors +
                                decoder.version_errors + decoder.type_errors +
                                decoder.range_errors + decoder.overflows);

  if (LimbParsePacket(data, size, &msg) == LIMB_OK) CheckPacketReencodes(&msg, data, size);

  /* The input as a packet with its CRC made valid, so that the fuzzer gets
   * past the CRC to the version, type, length and range checks; the stream
   * decoder must agree with the parser on it. */
  if (size >= kLimbHeaderSize + kLimbCrcSize && size <= 2 * kLimbMaxFrame) {
    uint8_t packet[2 * kLimbMaxFrame];
    uint16_t crc;
    int parsed, pushed = 0;
    memcpy(packet, data, size);
    crc = LimbCrc16(packet, size - kLimbCrcSize);
    packet[size - 2] = (uint8_t)crc;
    packet[size - 1] = (uint8_t)(crc >> 8);
    parsed = LimbParsePacket(packet, size, &msg);
    Check(parsed != LIMB_ERR_CRC && parsed <= LIMB_OK && parsed >= LIMB_ERR_RANGE);
    if (parsed == LIMB_OK) CheckPacketReencodes(&msg, packet, size);
    n = LimbCobsEncode(packet, size, encoded, sizeof encoded);
    Check(n > 0);
    encoded[n] = 0;
    LimbDecoderInit(&decoder);
    for (i = 0; i <= n; ++i) {
      int r = LimbDecoderPush(&decoder, encoded[i], &msg);
      Check(r == 0 || i == n);
      if (i == n) pushed = r;
    }
    if (n > sizeof decoder.buf) {
      Check(pushed == LIMB_ERR_OVERFLOW);
    } else {
      Check(parsed == LIMB_OK ? pushed == 1 : pushed == parsed);
    }
  }

  if (size <= kCobsMax) {
    n = LimbCobsDecode(data, size, decoded, sizeof decoded);
    if (n > 0) {
      size_t e = LimbCobsEncode(decoded, n, encoded, sizeof encoded);
      Check(e > 0 && e <= n + n / 254 + 1);
      Check(memchr(encoded, 0, e) == NULL);
      Check(LimbCobsDecode(encoded, e, again, sizeof again) == n);
      Check(memcmp(again, decoded, n) == 0);
    }
  }
  return 0;
}
