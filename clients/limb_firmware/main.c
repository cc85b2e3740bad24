/* The limb firmware (issue: limb firmware; thesis §3.7): an ATmega328P on
 * an Arduino UNO that heats four SMA coils by PWM on the gateway's COMMANDs,
 * samples the two-axis bend sensor at 50 Hz and protects the limb on its
 * own through LimbGuard, whatever the gateway does.
 *
 * Main loop (never blocks; sleeps in idle mode until the next interrupt, at
 * the latest the 1 kHz clock tick):
 *   - feed received bytes to LimbDecoder; HELLO -> all off + DEVICE_INFO,
 *     COMMAND -> LimbGuardCommand, HEARTBEAT -> STATUS;
 *   - LimbGuardTick -> the duties applied to the coils; every coil is also
 *     held off while the bend sensor fails (LIMB_DEV_FAULT_SENSOR): without
 *     the angle the gateway's safety filter is blind;
 *   - every 20 ms a sensor sample (TWI, interrupt driven, 5 ms timeout) and a
 *     SENSOR message; every 100 ms a STATUS message;
 *   - pat the hardware watchdog (250 ms): a firmware hang resets the MCU,
 *     and the reset leaves every coil off (pins are inputs, gate pull-downs).
 * Every coil is off from reset until the first valid COMMAND. */
#include <avr/eeprom.h>
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <avr/wdt.h>
#include <stdint.h>

#include "clients/limb_firmware/bend_sensor.h"
#include "clients/limb_firmware/board.h"
#include "clients/limb_firmware/clock.h"
#include "clients/limb_firmware/coils.h"
#include "clients/limb_firmware/uart.h"
#include "libs/limb_protocol/limb_guard.h"
#include "libs/limb_protocol/limb_protocol.h"

#define kSensorPeriodMs 20u
#define kStatusPeriodMs 100u

/* MCUSR at reset, saved before anything else runs: read and cleared in
 * .init3 (the watchdog stays armed at 16 ms after a watchdog reset unless
 * WDRF is cleared and the watchdog disabled right away). Optiboot, the UNO's
 * bootloader, clears MCUSR itself and hands its value over in r2; that value
 * is used when MCUSR reads 0. */
static uint8_t g_reset_flags __attribute__((section(".noinit")));

void SaveResetFlags(void) __attribute__((naked, used, section(".init3")));
void SaveResetFlags(void) {
  uint8_t from_bootloader;
  __asm__ __volatile__("mov %0, r2" : "=r"(from_bootloader));
  g_reset_flags = MCUSR;
  if (g_reset_flags == 0) g_reset_flags = from_bootloader;
  MCUSR = 0;
  wdt_disable();
}

static uint8_t ResetCause(uint8_t flags) {
  if (flags & (1u << PORF)) return LIMB_RESET_POWER_ON;
  if (flags & (1u << WDRF)) return LIMB_RESET_WATCHDOG;
  if (flags & (1u << BORF)) return LIMB_RESET_BROWN_OUT;
  if (flags & (1u << EXTRF)) return LIMB_RESET_EXTERNAL;
  return LIMB_RESET_UNKNOWN;
}

static LimbDecoder g_decoder;
static LimbGuard g_guard;
static uint16_t g_tx_seq;
static uint8_t g_reset_cause;
static uint8_t g_sensor_status = LIMB_SENSOR_NO_ANSWER; /* no sample yet */
static uint8_t g_rx_error;                              /* a frame was rejected since the last STATUS */
static uint16_t g_applied[kLimbNumCoils];

static void Send(LimbMessage* msg) {
  uint8_t frame[kLimbMaxFrame];
  size_t n;
  msg->seq = g_tx_seq++;
  n = LimbEncode(msg, frame, sizeof frame);
  if (n > 0) UartWrite(frame, (uint8_t)n);
}

/* Device id: EEPROM bytes 0..3 (little endian), written once per board;
 * an erased EEPROM reads 0xFFFFFFFF. */
static uint32_t DeviceId(void) { return eeprom_read_dword((const uint32_t*)0); }

static void SendDeviceInfo(uint32_t nonce) {
  LimbMessage m;
  LimbDeviceInfoMsg* d = &m.body.device_info;
  m.type = LIMB_MSG_DEVICE_INFO;
  d->fw_major = kBoardFwMajor;
  d->fw_minor = kBoardFwMinor;
  d->fw_patch = kBoardFwPatch;
  d->protocol_version = kLimbProtocolVersion;
  d->nonce = nonce;
  d->device_id = DeviceId();
  d->sensor_period_ms = kSensorPeriodMs;
  d->command_timeout_ms = g_guard.config.command_timeout_ms;
  d->max_duty_permille = g_guard.config.max_duty_permille;
  d->max_on_time_100ms = (uint16_t)(g_guard.config.max_on_time_ms / 100u);
  d->reset_cause = g_reset_cause;
  Send(&m);
}

static void SendStatus(uint32_t now) {
  LimbMessage m;
  LimbStatusMsg* s = &m.body.status;
  uint8_t c;
  uint32_t rejected = g_decoder.rejected;
  m.type = LIMB_MSG_STATUS;
  LimbGuardStatus(&g_guard, now, s);
  for (c = 0; c < kLimbNumCoils; ++c) s->duty_permille[c] = g_applied[c];
  if (g_sensor_status != LIMB_SENSOR_OK) s->fault_flags |= LIMB_DEV_FAULT_SENSOR;
  if (g_reset_cause == LIMB_RESET_WATCHDOG) s->fault_flags |= LIMB_DEV_FAULT_WATCHDOG_RESET;
  if (g_rx_error) s->fault_flags |= LIMB_DEV_FAULT_RX_ERROR;
  g_rx_error = 0;
  s->rx_rejected = rejected > 0xFFFFu ? 0xFFFFu : (uint16_t)rejected;
  Send(&m);
}

static void ApplyDuties(uint32_t now);

static void Handle(const LimbMessage* m, uint32_t now) {
  switch (m->type) {
    case LIMB_MSG_HELLO:
      LimbGuardAllOff(&g_guard);
      SendDeviceInfo(m->body.hello.nonce);
      break;
    case LIMB_MSG_COMMAND:
      LimbGuardCommand(&g_guard, &m->body.command, m->seq, now);
#ifdef LIMB_FW_TEST_HANG_DUTY
      /* Test builds only: a COMMAND with this up duty hangs the main loop
       * with the coils on, so a test can watch the watchdog reset. */
      if (m->body.command.duty_permille[0] == LIMB_FW_TEST_HANG_DUTY) {
        ApplyDuties(now);
        for (;;) {
        }
      }
#endif
      break;
    case LIMB_MSG_HEARTBEAT: SendStatus(now); break;
    default: break; /* device -> host types: not for us */
  }
}

static void ApplyDuties(uint32_t now) {
  uint16_t duty[kLimbNumCoils];
  uint8_t c, changed = 0;
  LimbGuardTick(&g_guard, now, duty);
  for (c = 0; c < kLimbNumCoils; ++c) {
    if (g_sensor_status != LIMB_SENSOR_OK) duty[c] = 0;
    if (duty[c] != g_applied[c]) changed = 1;
    g_applied[c] = duty[c];
  }
  if (changed) CoilsSet(g_applied);
}

static void SleepUntilInterrupt(void) {
  cli();
  sleep_enable();
  sei(); /* the instruction after SEI runs before any interrupt: no lost wake-up */
  sleep_cpu();
  sleep_disable();
}

int main(void) {
  LimbGuardConfig config;
  LimbMessage msg;
  LimbMessage sensor;
  uint32_t now, next_sensor, next_status;
  uint8_t byte;
  int r;

  CoilsInit(); /* first: every coil off */
  g_reset_cause = ResetCause(g_reset_flags);
  LimbGuardDefaultConfig(&config);
  LimbGuardInit(&g_guard, &config);
  LimbDecoderInit(&g_decoder);
  ClockInit();
  UartInit();
  BendSensorInit();
  set_sleep_mode(SLEEP_MODE_IDLE);
  wdt_enable(WDTO_250MS);
  sei();

  now = ClockMillis();
  next_sensor = now + kSensorPeriodMs;
  next_status = now + kStatusPeriodMs;
  sensor.type = LIMB_MSG_SENSOR;
  for (;;) {
    wdt_reset();
    now = ClockMillis();
    while (UartRead(&byte)) {
      r = LimbDecoderPush(&g_decoder, byte, &msg);
      if (r == 1) {
        Handle(&msg, now);
      } else if (r < 0) {
        g_rx_error = 1;
      }
    }
    ApplyDuties(now);
    if ((int32_t)(now - next_sensor) >= 0) {
      next_sensor += kSensorPeriodMs;
      if ((int32_t)(now - next_sensor) >= 0) next_sensor = now + kSensorPeriodMs; /* overrun */
      BendSensorStart(now);
    }
    if (BendSensorPoll(now, &sensor.body.sensor)) {
      g_sensor_status = sensor.body.sensor.sensor_status;
      ApplyDuties(now);
      Send(&sensor);
    }
    if ((int32_t)(now - next_status) >= 0) {
      next_status += kStatusPeriodMs;
      if ((int32_t)(now - next_status) >= 0) next_status = now + kStatusPeriodMs;
      SendStatus(now);
    }
    SleepUntilInterrupt();
  }
}
