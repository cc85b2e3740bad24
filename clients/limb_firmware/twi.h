/* Interrupt-driven TWI (I2C) master, one transaction at a time: START,
 * SLA+W or SLA+R, `len` data bytes, STOP. The caller starts a transaction
 * and polls TwiResult(); the TWI ISR advances the bus state, so the main
 * loop never spins on TWINT. A transaction that has not finished within the
 * caller's timeout is aborted with TwiAbort() (TWI disabled and re-enabled,
 * which releases SDA/SCL), so a dead or stuck sensor cannot hang the
 * firmware (it then reports LIMB_SENSOR_NO_ANSWER). */
#ifndef COSAFE_CLIENTS_LIMB_FIRMWARE_TWI_H_
#define COSAFE_CLIENTS_LIMB_FIRMWARE_TWI_H_

#include <stdint.h>

typedef enum {
  TWI_IDLE = 0,  /* no transaction yet */
  TWI_BUSY = 1,  /* in progress */
  TWI_DONE = 2,  /* every byte transferred and ACKed (the last read byte NACKed by us) */
  TWI_NACK = 3,  /* the slave did not acknowledge its address or a byte */
  TWI_ERROR = 4  /* bus error, lost arbitration, or aborted */
} TwiResult;

#define kTwiMaxLen 8

/* 100 kHz master (board.h), bus idle. */
void TwiInit(void);
/* Starts a write (`read` = 0) of `len` bytes from `data` or a read of `len`
 * bytes to an internal buffer, to 7-bit address `addr7`. Returns 0 when the
 * bus is busy or len is 0 or > kTwiMaxLen. */
uint8_t TwiStart(uint8_t addr7, uint8_t read, const uint8_t* data, uint8_t len);
TwiResult TwiResultGet(void);
/* The bytes of the last completed read. */
const volatile uint8_t* TwiReadBuffer(void);
void TwiAbort(void);

#endif /* COSAFE_CLIENTS_LIMB_FIRMWARE_TWI_H_ */
