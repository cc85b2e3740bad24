/* Limb serial protocol: CRC, COBS, packet (de)serialisation, stream decoder.
 * Layout and ranges: limb_protocol.h. */
#include "libs/limb_protocol/limb_protocol.h"

uint16_t LimbCrc16(const uint8_t* data, size_t len) {
  uint16_t crc = 0xFFFFu;
  while (len--) {
    uint8_t bit;
    crc ^= (uint16_t)((uint16_t)*data++ << 8);
    for (bit = 0; bit < 8; ++bit) {
      crc = (uint16_t)(((unsigned)crc << 1) ^ ((crc & 0x8000u) ? 0x1021u : 0u));
    }
  }
  return crc;
}

size_t LimbCobsEncode(const uint8_t* in, size_t len, uint8_t* out, size_t cap) {
  size_t code_pos = 0, o = 1, i;
  uint8_t code = 1;
  if (cap == 0) return 0;
  for (i = 0; i < len; ++i) {
    if (in[i] != 0) {
      if (o >= cap) return 0;
      out[o++] = in[i];
      ++code;
    }
    /* A zero, or a full group of 254 non-zero bytes, closes the group. */
    if (in[i] == 0 || code == 0xFF) {
      if (o >= cap) return 0;
      out[code_pos] = code;
      code_pos = o++;
      code = 1;
    }
  }
  out[code_pos] = code;
  return o;
}

/* Returns 1 and the decoded length in *out_len, or 0 on a malformed block or
 * when the output does not fit. */
static uint8_t CobsDecode(const uint8_t* in, size_t len, uint8_t* out, size_t cap,
                          size_t* out_len) {
  size_t i = 0, o = 0;
  while (i < len) {
    uint8_t code = in[i++], k;
    if (code == 0 || (size_t)(code - 1) > len - i) return 0;
    for (k = 1; k < code; ++k) {
      if (in[i] == 0 || o >= cap) return 0;
      out[o++] = in[i++];
    }
    /* Every group but a full one and the last ends with an implied zero. */
    if (code != 0xFF && i < len) {
      if (o >= cap) return 0;
      out[o++] = 0;
    }
  }
  *out_len = o;
  return 1;
}

size_t LimbCobsDecode(const uint8_t* in, size_t len, uint8_t* out, size_t cap) {
  size_t n;
  return CobsDecode(in, len, out, cap, &n) ? n : 0;
}

int LimbPayloadSize(uint8_t type) {
  switch (type) {
    case LIMB_MSG_HELLO: return 4;
    case LIMB_MSG_DEVICE_INFO: return 21;
    case LIMB_MSG_SENSOR: return 13;
    case LIMB_MSG_COMMAND: return 10;
    case LIMB_MSG_STATUS: return 26;
    case LIMB_MSG_HEARTBEAT: return 4;
    default: return -1;
  }
}

static uint8_t* Put16(uint8_t* p, uint16_t v) {
  p[0] = (uint8_t)v;
  p[1] = (uint8_t)(v >> 8);
  return p + 2;
}

static uint8_t* Put32(uint8_t* p, uint32_t v) {
  return Put16(Put16(p, (uint16_t)v), (uint16_t)(v >> 16));
}

static uint16_t Get16(const uint8_t* p) { return (uint16_t)(p[0] | ((uint16_t)p[1] << 8)); }

static uint32_t Get32(const uint8_t* p) {
  return (uint32_t)Get16(p) | ((uint32_t)Get16(p + 2) << 16);
}

/* Two's complement bit pattern to int32_t without implementation-defined
 * conversion. */
static int32_t ToI32(uint32_t v) {
  return (v & 0x80000000u) ? (int32_t)(v - 0x80000000u) - INT32_MAX - 1 : (int32_t)v;
}

static uint8_t DutiesValid(const uint16_t* duty) {
  uint8_t c;
  for (c = 0; c < kLimbNumCoils; ++c) {
    if (duty[c] > kLimbDutyFull) return 0;
  }
  return 1;
}

/* The range checks shared by LimbEncode and LimbParsePacket. */
static uint8_t FieldsValid(const LimbMessage* m) {
  switch (m->type) {
    case LIMB_MSG_DEVICE_INFO:
      return m->body.device_info.reset_cause <= LIMB_RESET_UNKNOWN &&
             m->body.device_info.command_timeout_ms >= 1 &&
             m->body.device_info.max_duty_permille <= kLimbDutyFull;
    case LIMB_MSG_SENSOR: return m->body.sensor.sensor_status <= LIMB_SENSOR_BAD_DATA;
    case LIMB_MSG_COMMAND:
      return DutiesValid(m->body.command.duty_permille) && m->body.command.timeout_ms >= 1;
    case LIMB_MSG_STATUS: return DutiesValid(m->body.status.duty_permille);
    default: return 1;
  }
}

size_t LimbEncode(const LimbMessage* msg, uint8_t* out, size_t cap) {
  uint8_t packet[kLimbMaxPacket];
  uint8_t* p = packet + kLimbHeaderSize;
  int payload = LimbPayloadSize(msg->type);
  size_t n;
  uint8_t c;
  if (payload < 0 || !FieldsValid(msg) || cap < 1) return 0;
  packet[0] = kLimbProtocolVersion;
  packet[1] = msg->type;
  Put16(packet + 2, msg->seq);
  switch (msg->type) {
    case LIMB_MSG_HELLO: p = Put32(p, msg->body.hello.nonce); break;
    case LIMB_MSG_DEVICE_INFO: {
      const LimbDeviceInfoMsg* d = &msg->body.device_info;
      *p++ = d->fw_major;
      *p++ = d->fw_minor;
      *p++ = d->fw_patch;
      *p++ = d->protocol_version;
      p = Put32(Put32(p, d->nonce), d->device_id);
      p = Put16(Put16(p, d->sensor_period_ms), d->command_timeout_ms);
      p = Put16(Put16(p, d->max_duty_permille), d->max_on_time_100ms);
      *p++ = d->reset_cause;
      break;
    }
    case LIMB_MSG_SENSOR: {
      const LimbSensorMsg* s = &msg->body.sensor;
      p = Put32(p, s->device_time_ms);
      p = Put32(Put32(p, (uint32_t)s->theta_x_mdeg), (uint32_t)s->theta_y_mdeg);
      *p++ = s->sensor_status;
      break;
    }
    case LIMB_MSG_COMMAND:
      for (c = 0; c < kLimbNumCoils; ++c) p = Put16(p, msg->body.command.duty_permille[c]);
      p = Put16(p, msg->body.command.timeout_ms);
      break;
    case LIMB_MSG_STATUS: {
      const LimbStatusMsg* s = &msg->body.status;
      p = Put32(p, s->device_time_ms);
      for (c = 0; c < kLimbNumCoils; ++c) p = Put16(p, s->duty_permille[c]);
      for (c = 0; c < kLimbNumCoils; ++c) p = Put16(p, s->on_time_100ms[c]);
      p = Put16(Put16(Put16(p, s->fault_flags), s->last_command_seq), s->rx_rejected);
      break;
    }
    default: p = Put32(p, msg->body.heartbeat.host_time_ms); break;
  }
  p = Put16(p, LimbCrc16(packet, (size_t)(p - packet)));
  n = LimbCobsEncode(packet, (size_t)(p - packet), out, cap - 1);
  if (n == 0) return 0;
  out[n] = 0;
  return n + 1;
}

int LimbParsePacket(const uint8_t* packet, size_t len, LimbMessage* out) {
  const uint8_t* p = packet + kLimbHeaderSize;
  int payload;
  uint8_t c;
  if (len < kLimbHeaderSize + kLimbCrcSize) return LIMB_ERR_LENGTH;
  if (LimbCrc16(packet, len - kLimbCrcSize) != Get16(packet + len - kLimbCrcSize)) {
    return LIMB_ERR_CRC;
  }
  if (packet[0] != kLimbProtocolVersion) return LIMB_ERR_VERSION;
  payload = LimbPayloadSize(packet[1]);
  if (payload < 0) return LIMB_ERR_TYPE;
  if (len != (size_t)payload + kLimbHeaderSize + kLimbCrcSize) return LIMB_ERR_LENGTH;
  out->type = packet[1];
  out->seq = Get16(packet + 2);
  switch (out->type) {
    case LIMB_MSG_HELLO: out->body.hello.nonce = Get32(p); break;
    case LIMB_MSG_DEVICE_INFO: {
      LimbDeviceInfoMsg* d = &out->body.device_info;
      d->fw_major = p[0];
      d->fw_minor = p[1];
      d->fw_patch = p[2];
      d->protocol_version = p[3];
      d->nonce = Get32(p + 4);
      d->device_id = Get32(p + 8);
      d->sensor_period_ms = Get16(p + 12);
      d->command_timeout_ms = Get16(p + 14);
      d->max_duty_permille = Get16(p + 16);
      d->max_on_time_100ms = Get16(p + 18);
      d->reset_cause = p[20];
      break;
    }
    case LIMB_MSG_SENSOR: {
      LimbSensorMsg* s = &out->body.sensor;
      s->device_time_ms = Get32(p);
      s->theta_x_mdeg = ToI32(Get32(p + 4));
      s->theta_y_mdeg = ToI32(Get32(p + 8));
      s->sensor_status = p[12];
      break;
    }
    case LIMB_MSG_COMMAND:
      for (c = 0; c < kLimbNumCoils; ++c) out->body.command.duty_permille[c] = Get16(p + 2 * c);
      out->body.command.timeout_ms = Get16(p + 8);
      break;
    case LIMB_MSG_STATUS: {
      LimbStatusMsg* s = &out->body.status;
      s->device_time_ms = Get32(p);
      for (c = 0; c < kLimbNumCoils; ++c) {
        s->duty_permille[c] = Get16(p + 4 + 2 * c);
        s->on_time_100ms[c] = Get16(p + 12 + 2 * c);
      }
      s->fault_flags = Get16(p + 20);
      s->last_command_seq = Get16(p + 22);
      s->rx_rejected = Get16(p + 24);
      break;
    }
    default: out->body.heartbeat.host_time_ms = Get32(p); break;
  }
  return FieldsValid(out) ? LIMB_OK : LIMB_ERR_RANGE;
}

void LimbDecoderInit(LimbDecoder* decoder) {
  uint8_t* p = (uint8_t*)decoder;
  size_t i;
  for (i = 0; i < sizeof *decoder; ++i) p[i] = 0;
}

static int Reject(LimbDecoder* d, int result) {
  ++d->rejected;
  switch (result) {
    case LIMB_ERR_COBS: ++d->cobs_errors; break;
    case LIMB_ERR_LENGTH: ++d->length_errors; break;
    case LIMB_ERR_CRC: ++d->crc_errors; break;
    case LIMB_ERR_VERSION: ++d->version_errors; break;
    case LIMB_ERR_TYPE: ++d->type_errors; break;
    case LIMB_ERR_RANGE: ++d->range_errors; break;
    default: ++d->overflows; break;
  }
  return result;
}

int LimbDecoderPush(LimbDecoder* decoder, uint8_t byte, LimbMessage* out) {
  uint8_t packet[kLimbMaxFrame];
  size_t n, len = decoder->len;
  int result;
  if (byte != 0) {
    if (decoder->overflowed) return 0;
    if (len >= sizeof decoder->buf) {
      decoder->overflowed = 1;
      decoder->len = 0;
      return 0;
    }
    decoder->buf[decoder->len++] = byte;
    return 0;
  }
  decoder->len = 0;
  if (decoder->overflowed) {
    decoder->overflowed = 0;
    return Reject(decoder, LIMB_ERR_OVERFLOW);
  }
  if (len == 0) return 0;
  /* buf holds no 0x00 and fits in packet, so a failure is malformed COBS. */
  if (!CobsDecode(decoder->buf, len, packet, sizeof packet, &n)) {
    return Reject(decoder, LIMB_ERR_COBS);
  }
  result = LimbParsePacket(packet, n, out);
  if (result != LIMB_OK) return Reject(decoder, result);
  ++decoder->frames_ok;
  return 1;
}
