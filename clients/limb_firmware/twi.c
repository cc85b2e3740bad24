#include "clients/limb_firmware/twi.h"

#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>
#include <util/twi.h>

#include "clients/limb_firmware/board.h"

#define kTwiGo ((uint8_t)((1u << TWINT) | (1u << TWEN) | (1u << TWIE)))
#define kTwiStop ((uint8_t)((1u << TWINT) | (1u << TWEN) | (1u << TWSTO)))

static volatile uint8_t g_buf[kTwiMaxLen];
static volatile uint8_t g_sla, g_len, g_index;
static volatile uint8_t g_result = TWI_IDLE;

static void Finish(uint8_t result) {
  TWCR = kTwiStop; /* STOP; the interrupt stays off until the next START */
  g_result = result;
}

ISR(TWI_vect) {
  switch (TW_STATUS) {
    case TW_START:
    case TW_REP_START:
      TWDR = g_sla;
      TWCR = kTwiGo;
      break;
    case TW_MT_SLA_ACK:
    case TW_MT_DATA_ACK:
      if (g_index < g_len) {
        TWDR = g_buf[g_index++];
        TWCR = kTwiGo;
      } else {
        Finish(TWI_DONE);
      }
      break;
    case TW_MR_SLA_ACK:
      TWCR = (uint8_t)(kTwiGo | (g_len > 1 ? (1u << TWEA) : 0u));
      break;
    case TW_MR_DATA_ACK:
      g_buf[g_index++] = TWDR;
      TWCR = (uint8_t)(kTwiGo | (g_index + 1u < g_len ? (1u << TWEA) : 0u));
      break;
    case TW_MR_DATA_NACK:
      g_buf[g_index++] = TWDR;
      Finish(g_index == g_len ? TWI_DONE : TWI_ERROR);
      break;
    case TW_MT_SLA_NACK:
    case TW_MR_SLA_NACK:
    case TW_MT_DATA_NACK:
      Finish(TWI_NACK);
      break;
    default: /* TW_MT_ARB_LOST, TW_BUS_ERROR, anything unexpected */
      Finish(TWI_ERROR);
      break;
  }
}

void TwiInit(void) {
  TWSR = 0; /* prescaler 1 */
  TWBR = (uint8_t)kBoardTwiTwbr;
  TWCR = (uint8_t)(1u << TWEN);
  g_result = TWI_IDLE;
}

uint8_t TwiStart(uint8_t addr7, uint8_t read, const uint8_t* data, uint8_t len) {
  uint8_t i;
  if (len == 0 || len > kTwiMaxLen || g_result == TWI_BUSY) return 0;
  if (TWCR & (1u << TWSTO)) return 0; /* the previous STOP is still on the bus */
  for (i = 0; i < len; ++i) g_buf[i] = read ? 0u : data[i];
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    g_sla = (uint8_t)((addr7 << 1) | (read ? TW_READ : TW_WRITE));
    g_len = len;
    g_index = 0;
    g_result = TWI_BUSY;
    TWCR = (uint8_t)(kTwiGo | (1u << TWSTA));
  }
  return 1;
}

TwiResult TwiResultGet(void) { return (TwiResult)g_result; }

const volatile uint8_t* TwiReadBuffer(void) { return g_buf; }

void TwiAbort(void) {
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    TWCR = 0; /* disable: the TWI module lets go of SDA and SCL */
    g_result = TWI_ERROR;
    TWCR = (uint8_t)(1u << TWEN);
  }
}
