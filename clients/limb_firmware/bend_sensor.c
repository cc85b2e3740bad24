#include "clients/limb_firmware/bend_sensor.h"

#include "clients/limb_firmware/twi.h"

typedef enum {
  kSensorIdle = 0,
  kSensorModeWrite, /* POLLED_MODE command in flight */
  kSensorReadWait,  /* waiting for the bus to take the read */
  kSensorRead       /* 5-byte read in flight */
} SensorPhase;

static uint8_t g_phase = kSensorIdle;
static uint8_t g_polled; /* polled mode acknowledged since the last failure */
static uint32_t g_start_ms, g_phase_ms;

void BendSensorInit(void) {
  TwiInit();
  g_phase = kSensorIdle;
  g_polled = 0;
}

uint8_t BendSensorStart(uint32_t now_ms) {
  static const uint8_t kPolledMode[kBendSensorFrameSize] = {kBendSensorCmdPolledMode, 1, 0, 0, 0};
  if (g_phase != kSensorIdle) return 0;
  g_start_ms = now_ms;
  g_phase_ms = now_ms;
  if (!g_polled) {
    g_phase = TwiStart(kBendSensorAddress, 0, kPolledMode, kBendSensorFrameSize) ? kSensorModeWrite
                                                                                 : kSensorReadWait;
  } else {
    g_phase = kSensorReadWait;
  }
  return 1;
}

static int32_t RawToMdeg(uint8_t lo, uint8_t hi) {
  int16_t raw = (int16_t)((uint16_t)lo | ((uint16_t)hi << 8));
  return (int32_t)raw * 125 / 4;
}

static uint8_t Fail(LimbSensorMsg* out, uint8_t status) {
  if (TwiResultGet() == TWI_BUSY) TwiAbort();
  g_polled = 0;
  g_phase = kSensorIdle;
  out->device_time_ms = g_start_ms;
  out->theta_x_mdeg = 0;
  out->theta_y_mdeg = 0;
  out->sensor_status = status;
  return 1;
}

uint8_t BendSensorPoll(uint32_t now_ms, LimbSensorMsg* out) {
  static const uint8_t kNone[1] = {0};
  TwiResult result = TwiResultGet();
  const volatile uint8_t* buf;
  const int32_t max_mdeg = (int32_t)kBendSensorMaxAbsDeg * 1000;

  if (g_phase == kSensorIdle) return 0;
  if (now_ms - g_phase_ms > kBendSensorTimeoutMs) return Fail(out, LIMB_SENSOR_NO_ANSWER);
  switch (g_phase) {
    case kSensorModeWrite:
      if (result == TWI_BUSY) return 0;
      if (result != TWI_DONE) return Fail(out, LIMB_SENSOR_NO_ANSWER);
      g_polled = 1;
      g_phase = kSensorReadWait;
      g_phase_ms = now_ms;
      /* fall through */
    case kSensorReadWait:
      if (TwiStart(kBendSensorAddress, 1, kNone, kBendSensorFrameSize)) {
        g_phase = kSensorRead;
        g_phase_ms = now_ms;
      }
      return 0;
    case kSensorRead:
      if (result == TWI_BUSY) return 0;
      if (result != TWI_DONE) return Fail(out, LIMB_SENSOR_NO_ANSWER);
      buf = TwiReadBuffer();
      out->device_time_ms = g_start_ms;
      out->theta_x_mdeg = RawToMdeg(buf[1], buf[2]);
      out->theta_y_mdeg = RawToMdeg(buf[3], buf[4]);
      g_phase = kSensorIdle;
      if (buf[0] != kBendSensorPacketSample || out->theta_x_mdeg > max_mdeg ||
          out->theta_x_mdeg < -max_mdeg || out->theta_y_mdeg > max_mdeg ||
          out->theta_y_mdeg < -max_mdeg) {
        out->theta_x_mdeg = 0;
        out->theta_y_mdeg = 0;
        out->sensor_status = LIMB_SENSOR_BAD_DATA;
        g_polled = 0;
        return 1;
      }
      out->sensor_status = LIMB_SENSOR_OK;
      return 1;
    default:
      return Fail(out, LIMB_SENSOR_NO_ANSWER);
  }
}
