#include "clients/limb_firmware/clock.h"

#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>

#include "clients/limb_firmware/board.h"

static volatile uint32_t g_millis;

ISR(TIMER1_COMPA_vect) { g_millis++; }

void ClockInit(void) {
  TCCR1A = 0;
  TCNT1 = 0;
  OCR1A = kBoardClockOcr1a;
  TCCR1B = (uint8_t)((1u << WGM12) | (1u << CS11) | (1u << CS10)); /* CTC, clk / 64 */
  TIMSK1 = (uint8_t)(1u << OCIE1A);
}

uint32_t ClockMillis(void) {
  uint32_t now;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { now = g_millis; }
  return now;
}
