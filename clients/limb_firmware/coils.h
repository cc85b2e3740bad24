/* The four SMA coil PWM outputs (board.h pin map). Duties are permille
 * (0..1000) in protocol order [up, down, left, right]; a duty maps to
 * OCR = round(duty * 256 / 1000) - 1 (fast PWM high time (OCR + 1) / 256),
 * and 0 disconnects the output and drives the pin low. */
#ifndef COSAFE_CLIENTS_LIMB_FIRMWARE_COILS_H_
#define COSAFE_CLIENTS_LIMB_FIRMWARE_COILS_H_

#include <stdint.h>

#include "libs/limb_protocol/limb_protocol.h"

/* Pins low and outputs, timers running, every coil off. */
void CoilsInit(void);
void CoilsSet(const uint16_t duty_permille[kLimbNumCoils]);
void CoilsAllOff(void);

#endif /* COSAFE_CLIENTS_LIMB_FIRMWARE_COILS_H_ */
