/* The serial protocol between the limb gateway (lab PC) and the limb
 * firmware (Arduino UNO, ATmega328P): framing, integrity and the message
 * set. One C99 implementation, compiled into the host code (gateway,
 * emulators, tests) and into the firmware (avr-gcc), so both ends parse
 * bytes the same way. No allocation, no stdio, no floating point.
 *
 * Frame on the wire:  COBS(packet) 0x00
 *   The packet is COBS-encoded (Consistent Overhead Byte Stuffing: no 0x00
 *   inside the encoded bytes), and a single 0x00 ends every frame, so a
 *   receiver resynchronises at the next 0x00 after line noise or a lost
 *   byte.
 * Packet (little endian):
 *   offset 0  u8   protocol version (kLimbProtocolVersion); another version
 *                  is rejected (LIMB_ERR_VERSION)
 *   offset 1  u8   message type (LimbMessageType)
 *   offset 2  u16  sequence number, per sender, +1 per packet (wraps)
 *   offset 4  ...  payload, its length fixed by the type (LimbPayloadSize)
 *   last 2    u16  CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no
 *                  reflection, no final xor) over every byte before it
 *
 * Messages (direction, payload):
 *   HELLO         host -> device   u32 host nonce. The device answers with
 *                                  DEVICE_INFO echoing the nonce; it also
 *                                  switches every coil off (a new session
 *                                  starts from the safe state).
 *   DEVICE_INFO   device -> host   firmware version (u8 major, minor,
 *                                  patch), u8 protocol version, u32 echoed
 *                                  nonce, u32 device id, u16 sensor period
 *                                  ms, u16 command timeout ms, u16 max duty
 *                                  (permille), u16 max continuous on-time
 *                                  (100 ms units), u8 reset cause
 *                                  (LimbResetCause).
 *   SENSOR        device -> host   u32 device time ms, i32 theta_x and i32
 *                                  theta_y (millidegrees), u8 sensor status
 *                                  (0 = ok, else LimbSensorStatus). Sent at
 *                                  the fixed sensor rate (50 Hz default).
 *   COMMAND       host -> device   four u16 duties in permille (0..1000) in
 *                                  coil order [up, down, left, right], u16
 *                                  timeout ms (1..65535): the device turns
 *                                  every coil off when no newer COMMAND
 *                                  arrives within min(this, its own command
 *                                  timeout).
 *   STATUS        device -> host   u32 device time ms, four u16 applied
 *                                  duties (permille), four u16 continuous
 *                                  on-times (100 ms units, saturating), u16
 *                                  fault flags (LimbDeviceFault bits), u16
 *                                  sequence number of the last COMMAND
 *                                  applied, u16 frames rejected since reset
 *                                  (saturating). Sent at 10 Hz and in
 *                                  answer to HEARTBEAT.
 *   HEARTBEAT     host -> device   u32 host time ms. Keeps nothing on: only
 *                                  COMMAND refreshes the command timeout.
 *
 * Values outside their range (a duty > 1000, a timeout of 0, an unknown
 * sensor status) make the whole packet invalid (LIMB_ERR_RANGE): a
 * receiver never applies a half-understood command. Checked: every duty
 * (COMMAND, STATUS, DEVICE_INFO max duty) <= 1000, every command timeout
 * (COMMAND, DEVICE_INFO) >= 1, sensor_status <= 2, reset_cause <= 4; the
 * other fields take any value (unknown fault bits included). */
#ifndef COSAFE_LIBS_LIMB_PROTOCOL_LIMB_PROTOCOL_H_
#define COSAFE_LIBS_LIMB_PROTOCOL_LIMB_PROTOCOL_H_

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define kLimbProtocolVersion 1
#define kLimbHeaderSize 4
#define kLimbCrcSize 2
#define kLimbMaxPayload 28
#define kLimbMaxPacket (kLimbHeaderSize + kLimbMaxPayload + kLimbCrcSize)
/* COBS adds at most one byte per 254 plus one; the delimiter is one more. */
#define kLimbMaxFrame (kLimbMaxPacket + kLimbMaxPacket / 254 + 2)
#define kLimbDutyFull 1000 /* permille = 100 % duty */
#define kLimbNumCoils 4    /* [up, down, left, right] */

typedef enum {
  LIMB_MSG_HELLO = 0x01,
  LIMB_MSG_DEVICE_INFO = 0x02,
  LIMB_MSG_SENSOR = 0x10,
  LIMB_MSG_COMMAND = 0x20,
  LIMB_MSG_STATUS = 0x30,
  LIMB_MSG_HEARTBEAT = 0x40
} LimbMessageType;

/* Bits of LimbStatusMsg.fault_flags: what the firmware's own protection did
 * or saw. Any bit but LIMB_DEV_FAULT_WATCHDOG_RESET means at least one coil
 * is held off by the firmware. */
typedef enum {
  LIMB_DEV_FAULT_COMMAND_TIMEOUT = 1u << 0, /* no valid COMMAND in time: all off */
  LIMB_DEV_FAULT_ON_TIME = 1u << 1,         /* a coil hit its max continuous on-time */
  LIMB_DEV_FAULT_DUTY_CAPPED = 1u << 2,     /* a commanded duty was above the cap */
  LIMB_DEV_FAULT_SENSOR = 1u << 3,          /* the bend sensor did not answer */
  LIMB_DEV_FAULT_WATCHDOG_RESET = 1u << 4,  /* the last reset was the watchdog's */
  LIMB_DEV_FAULT_RX_ERROR = 1u << 5         /* a frame was rejected since the last STATUS */
} LimbDeviceFault;

typedef enum {
  LIMB_SENSOR_OK = 0,
  LIMB_SENSOR_NO_ANSWER = 1, /* I2C NACK or timeout */
  LIMB_SENSOR_BAD_DATA = 2   /* answered out of range */
} LimbSensorStatus;

typedef enum {
  LIMB_RESET_POWER_ON = 0,
  LIMB_RESET_EXTERNAL = 1,
  LIMB_RESET_BROWN_OUT = 2,
  LIMB_RESET_WATCHDOG = 3,
  LIMB_RESET_UNKNOWN = 4
} LimbResetCause;

typedef struct {
  uint32_t nonce;
} LimbHelloMsg;

typedef struct {
  uint8_t fw_major, fw_minor, fw_patch;
  uint8_t protocol_version;
  uint32_t nonce;
  uint32_t device_id;
  uint16_t sensor_period_ms;
  uint16_t command_timeout_ms;
  uint16_t max_duty_permille;
  uint16_t max_on_time_100ms;
  uint8_t reset_cause; /* LimbResetCause */
} LimbDeviceInfoMsg;

typedef struct {
  uint32_t device_time_ms;
  int32_t theta_x_mdeg;
  int32_t theta_y_mdeg;
  uint8_t sensor_status; /* LimbSensorStatus */
} LimbSensorMsg;

typedef struct {
  uint16_t duty_permille[kLimbNumCoils];
  uint16_t timeout_ms;
} LimbCommandMsg;

typedef struct {
  uint32_t device_time_ms;
  uint16_t duty_permille[kLimbNumCoils];
  uint16_t on_time_100ms[kLimbNumCoils];
  uint16_t fault_flags; /* LimbDeviceFault bits */
  uint16_t last_command_seq;
  uint16_t rx_rejected;
} LimbStatusMsg;

typedef struct {
  uint32_t host_time_ms;
} LimbHeartbeatMsg;

typedef struct {
  uint8_t type; /* LimbMessageType */
  uint16_t seq;
  union {
    LimbHelloMsg hello;
    LimbDeviceInfoMsg device_info;
    LimbSensorMsg sensor;
    LimbCommandMsg command;
    LimbStatusMsg status;
    LimbHeartbeatMsg heartbeat;
  } body;
} LimbMessage;

/* Why a frame was rejected (negative results of the decoder). */
typedef enum {
  LIMB_OK = 0,
  LIMB_ERR_COBS = -1,     /* a COBS code byte points past the frame's end */
  LIMB_ERR_LENGTH = -2,   /* shorter than header + CRC, or not the type's size */
  LIMB_ERR_CRC = -3,      /* CRC mismatch */
  LIMB_ERR_VERSION = -4,  /* another protocol version */
  LIMB_ERR_TYPE = -5,     /* unknown message type */
  LIMB_ERR_RANGE = -6,    /* a field outside its range */
  LIMB_ERR_OVERFLOW = -7  /* more than kLimbMaxFrame bytes before a 0x00 */
} LimbResult;

/* CRC-16/CCITT-FALSE of `len` bytes (check value of "123456789": 0x29B1). */
uint16_t LimbCrc16(const uint8_t* data, size_t len);

/* COBS-encodes `len` bytes into `out` (capacity `cap`), without the
 * trailing delimiter. Returns the encoded length, or 0 when it does not fit. */
size_t LimbCobsEncode(const uint8_t* in, size_t len, uint8_t* out, size_t cap);
/* Decodes one COBS block (no 0x00 inside, delimiter excluded). Returns the
 * decoded length, or 0 on a malformed block or when it does not fit. */
size_t LimbCobsDecode(const uint8_t* in, size_t len, uint8_t* out, size_t cap);

/* Payload length of a message type; -1 for an unknown type. */
int LimbPayloadSize(uint8_t type);

/* Encodes `msg` as a complete frame (COBS + 0x00) into `out`. Returns the
 * frame length (<= kLimbMaxFrame), or 0 when `msg` is invalid (unknown type,
 * a field out of range) or `cap` is too small. */
size_t LimbEncode(const LimbMessage* msg, uint8_t* out, size_t cap);

/* Parses one decoded packet (after COBS). Returns LIMB_OK and fills `out`,
 * or a negative LimbResult; `out` is then unspecified. */
int LimbParsePacket(const uint8_t* packet, size_t len, LimbMessage* out);

/* Streaming receiver: feed bytes as they arrive. Counts what it accepted
 * and rejected; a rejected frame never reaches the caller. */
typedef struct {
  uint8_t buf[kLimbMaxFrame];
  size_t len;
  uint8_t overflowed; /* discarding until the next 0x00 */
  uint32_t frames_ok;
  uint32_t rejected; /* sum of the counters below */
  uint32_t cobs_errors, length_errors, crc_errors, version_errors, type_errors, range_errors,
      overflows;
} LimbDecoder;

void LimbDecoderInit(LimbDecoder* decoder);
/* Consumes one byte. Returns 1 when it completed a valid message (written
 * to `out`), 0 when the byte did not complete a frame (or ended an empty
 * one: consecutive 0x00 are ignored), or a negative LimbResult when it
 * completed a frame that was rejected (counted). An overlong frame is
 * reported (LIMB_ERR_OVERFLOW) by the 0x00 that ends it; a frame that
 * follows garbage without a 0x00 between them is lost with the garbage. */
int LimbDecoderPush(LimbDecoder* decoder, uint8_t byte, LimbMessage* out);

#ifdef __cplusplus
}
#endif

#endif /* COSAFE_LIBS_LIMB_PROTOCOL_LIMB_PROTOCOL_H_ */
