/* Firmware protection between the last COMMAND and the PWM outputs; the
 * rules are in limb_guard.h. Times are compared as unsigned differences, so
 * the uint32 millisecond clock may wrap. */
#include "libs/limb_protocol/limb_guard.h"

#include <stddef.h>

/* now - since, or 0 when `since` lies (slightly) in the future. */
static uint32_t Age(uint32_t now_ms, uint32_t since_ms) {
  uint32_t age = now_ms - since_ms;
  return age < 0x80000000u ? age : 0;
}

void LimbGuardDefaultConfig(LimbGuardConfig* config) {
  config->command_timeout_ms = kLimbGuardCommandTimeoutMs;
  config->max_duty_permille = kLimbGuardMaxDutyPermille;
  config->max_on_time_ms = kLimbGuardMaxOnTimeMs;
  config->cool_down_ms = kLimbGuardCoolDownMs;
}

void LimbGuardInit(LimbGuard* guard, const LimbGuardConfig* config) {
  uint8_t* p = (uint8_t*)guard;
  size_t i;
  for (i = 0; i < sizeof *guard; ++i) p[i] = 0;
  if (config) {
    guard->config = *config;
  } else {
    LimbGuardDefaultConfig(&guard->config);
  }
  if (guard->config.command_timeout_ms == 0) guard->config.command_timeout_ms = 1;
  if (guard->config.max_duty_permille > kLimbDutyFull) {
    guard->config.max_duty_permille = kLimbDutyFull;
  }
  if (guard->config.max_on_time_ms == 0) guard->config.max_on_time_ms = 1;
}

void LimbGuardCommand(LimbGuard* guard, const LimbCommandMsg* command, uint16_t seq,
                      uint32_t now_ms) {
  uint8_t c;
  for (c = 0; c < kLimbNumCoils; ++c) guard->commanded[c] = command->duty_permille[c];
  guard->command_timeout_ms = command->timeout_ms < guard->config.command_timeout_ms
                                  ? command->timeout_ms
                                  : guard->config.command_timeout_ms;
  guard->command_time_ms = now_ms;
  guard->has_command = 1;
  guard->timed_out = 0;
  guard->last_command_seq = seq;
}

void LimbGuardAllOff(LimbGuard* guard) {
  uint8_t c;
  for (c = 0; c < kLimbNumCoils; ++c) {
    guard->commanded[c] = 0;
    guard->applied[c] = 0;
    guard->on[c] = 0;
  }
  guard->has_command = 0;
  guard->timed_out = 0;
}

void LimbGuardTick(LimbGuard* guard, uint32_t now_ms, uint16_t out[kLimbNumCoils]) {
  uint16_t flags = 0;
  uint8_t c;
  if (guard->has_command && Age(now_ms, guard->command_time_ms) >= guard->command_timeout_ms) {
    guard->has_command = 0;
    guard->timed_out = 1;
  }
  if (guard->timed_out) flags |= LIMB_DEV_FAULT_COMMAND_TIMEOUT;
  for (c = 0; c < kLimbNumCoils; ++c) {
    uint16_t duty = guard->has_command ? guard->commanded[c] : 0;
    if (duty > guard->config.max_duty_permille) {
      duty = guard->config.max_duty_permille;
      flags |= LIMB_DEV_FAULT_DUTY_CAPPED;
    }
    /* Cool-down ends once now_ms reaches cool_until_ms (wrapping compare). */
    if (guard->cooling[c] && (uint32_t)(now_ms - guard->cool_until_ms[c]) < 0x80000000u) {
      guard->cooling[c] = 0;
    }
    if (guard->cooling[c]) {
      duty = 0;
      flags |= LIMB_DEV_FAULT_ON_TIME;
    }
    if (duty == 0) {
      guard->on[c] = 0;
    } else if (!guard->on[c]) {
      guard->on[c] = 1;
      guard->on_since_ms[c] = now_ms;
    } else if (Age(now_ms, guard->on_since_ms[c]) >= guard->config.max_on_time_ms) {
      duty = 0;
      guard->on[c] = 0;
      guard->cooling[c] = 1;
      guard->cool_until_ms[c] = now_ms + guard->config.cool_down_ms;
      flags |= LIMB_DEV_FAULT_ON_TIME;
    }
    guard->applied[c] = duty;
    out[c] = duty;
  }
  guard->active_flags = flags;
  guard->fault_flags |= flags;
}

void LimbGuardStatus(LimbGuard* guard, uint32_t now_ms, LimbStatusMsg* status) {
  uint8_t c;
  status->device_time_ms = now_ms;
  for (c = 0; c < kLimbNumCoils; ++c) {
    uint32_t on_100ms = guard->on[c] ? Age(now_ms, guard->on_since_ms[c]) / 100u : 0;
    status->duty_permille[c] = guard->applied[c];
    status->on_time_100ms[c] = on_100ms > 0xFFFFu ? 0xFFFFu : (uint16_t)on_100ms;
  }
  status->fault_flags = guard->fault_flags;
  status->last_command_seq = guard->last_command_seq;
  status->rx_rejected = 0;
  guard->fault_flags = guard->active_flags;
}
