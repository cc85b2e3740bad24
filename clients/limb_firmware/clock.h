/* The firmware's millisecond clock: Timer 1 in CTC mode interrupting at
 * 1 kHz (board.h). The count wraps after 49.7 days; LimbGuard and the
 * schedulers compare times by unsigned difference, so the wrap is harmless.
 * The tick also wakes the main loop from idle sleep every millisecond. */
#ifndef COSAFE_CLIENTS_LIMB_FIRMWARE_CLOCK_H_
#define COSAFE_CLIENTS_LIMB_FIRMWARE_CLOCK_H_

#include <stdint.h>

void ClockInit(void);
uint32_t ClockMillis(void);

#endif /* COSAFE_CLIENTS_LIMB_FIRMWARE_CLOCK_H_ */
