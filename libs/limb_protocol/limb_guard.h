/* The limb firmware's own protection (issue: limb firmware), as portable C
 * so that the same code runs on the ATmega328P, in the pty emulator and in
 * host unit tests. It sits between the last valid COMMAND and the PWM
 * outputs and decides, every tick, the duties actually applied:
 *   1. command timeout: no valid COMMAND within min(command's timeout_ms,
 *      config.command_timeout_ms) -> every coil off (LIMB_DEV_FAULT_
 *      COMMAND_TIMEOUT), until the next COMMAND;
 *   2. duty cap: a duty above config.max_duty_permille is applied as the cap
 *      (LIMB_DEV_FAULT_DUTY_CAPPED while it lasts);
 *   3. maximum continuous on-time: a coil whose applied duty has been > 0
 *      for config.max_on_time_ms without a break is forced off
 *      (LIMB_DEV_FAULT_ON_TIME) and held off for config.cool_down_ms
 *      (SMA overheating damages the actuators, thesis §3.1), after which
 *      the current command applies again;
 *   4. HELLO or a reset: all off.
 * Time is the caller's millisecond clock (uint32, wrapping arithmetic is
 * handled). No allocation, no floating point. */
#ifndef COSAFE_LIBS_LIMB_PROTOCOL_LIMB_GUARD_H_
#define COSAFE_LIBS_LIMB_PROTOCOL_LIMB_GUARD_H_

#include <stdint.h>

#include "libs/limb_protocol/limb_protocol.h"

#ifdef __cplusplus
extern "C" {
#endif

/* Firmware defaults (the DEVICE_INFO message reports them). */
#define kLimbGuardCommandTimeoutMs 200u
#define kLimbGuardMaxDutyPermille 900u
#define kLimbGuardMaxOnTimeMs 15000u
#define kLimbGuardCoolDownMs 5000u

typedef struct {
  uint16_t command_timeout_ms; /* ms, 1..65535; default 200 */
  uint16_t max_duty_permille;  /* permille, 0..1000; default 900 */
  uint32_t max_on_time_ms;     /* ms, >= 1; default 15000 */
  uint32_t cool_down_ms;       /* ms; default 5000 */
} LimbGuardConfig;

typedef struct {
  LimbGuardConfig config;
  uint16_t commanded[kLimbNumCoils]; /* last valid command, permille */
  uint16_t applied[kLimbNumCoils];   /* what Tick last decided */
  uint32_t command_time_ms;          /* when the last command arrived */
  uint16_t command_timeout_ms;       /* effective timeout of that command */
  uint8_t has_command;               /* 0 until the first command, and after a timeout */
  uint32_t on_since_ms[kLimbNumCoils];  /* start of the current on-period */
  uint8_t on[kLimbNumCoils];            /* applied > 0 at the last tick */
  uint32_t cool_until_ms[kLimbNumCoils];
  uint8_t cooling[kLimbNumCoils];
  uint16_t fault_flags; /* LimbDeviceFault bits of the last tick (sticky until Status read) */
  uint16_t last_command_seq;
  uint8_t timed_out;     /* the last command timed out; cleared by a COMMAND or AllOff */
  uint16_t active_flags; /* the fault bits that held at the last tick */
} LimbGuard;

void LimbGuardDefaultConfig(LimbGuardConfig* config);
/* Every coil off, no command. `config` NULL means the defaults; values out
 * of their range are clamped into it. */
void LimbGuardInit(LimbGuard* guard, const LimbGuardConfig* config);
/* A valid COMMAND arrived at `now_ms`. */
void LimbGuardCommand(LimbGuard* guard, const LimbCommandMsg* command, uint16_t seq,
                      uint32_t now_ms);
/* All coils off now (HELLO, host request); the command is forgotten. */
void LimbGuardAllOff(LimbGuard* guard);
/* Decides the duties to apply at `now_ms` into `out` (permille). */
void LimbGuardTick(LimbGuard* guard, uint32_t now_ms, uint16_t out[kLimbNumCoils]);
/* Fills a STATUS message from the guard's state at `now_ms` and clears the
 * sticky fault bits that no longer hold. The guard sets only the
 * COMMAND_TIMEOUT, ON_TIME and DUTY_CAPPED bits; the caller ORs in SENSOR,
 * WATCHDOG_RESET and RX_ERROR and fills rx_rejected (set to 0 here). */
void LimbGuardStatus(LimbGuard* guard, uint32_t now_ms, LimbStatusMsg* status);

#ifdef __cplusplus
}
#endif

#endif /* COSAFE_LIBS_LIMB_PROTOCOL_LIMB_GUARD_H_ */
