/* USART0 at 115200 8N1 (U2X, board.h), interrupt driven both ways so the
 * main loop never waits on the line: received bytes land in a ring buffer
 * (RX complete ISR), frames to send are queued whole into a TX ring buffer
 * drained by the data-register-empty ISR. A full RX buffer drops the byte
 * (counted; the frame's CRC then fails and LimbDecoder resynchronises at the
 * next 0x00); a frame that does not fit the TX buffer is dropped whole. */
#ifndef COSAFE_CLIENTS_LIMB_FIRMWARE_UART_H_
#define COSAFE_CLIENTS_LIMB_FIRMWARE_UART_H_

#include <stdint.h>

#define kUartRxSize 64  /* power of two */
#define kUartTxSize 128 /* power of two */

void UartInit(void);
/* Next received byte into `byte`: 1, or 0 when none is waiting. */
uint8_t UartRead(uint8_t* byte);
/* Queues `len` bytes: 1, or 0 (nothing queued) when they do not fit. */
uint8_t UartWrite(const uint8_t* data, uint8_t len);
/* Bytes lost to a full RX buffer or a hardware overrun/framing error. */
uint16_t UartRxDropped(void);

#endif /* COSAFE_CLIENTS_LIMB_FIRMWARE_UART_H_ */
