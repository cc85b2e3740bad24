#include "clients/limb_firmware/uart.h"

#include <avr/interrupt.h>
#include <avr/io.h>
#include <util/atomic.h>

#include "clients/limb_firmware/board.h"

static volatile uint8_t g_rx[kUartRxSize];
static volatile uint8_t g_rx_head, g_rx_tail;
static volatile uint8_t g_tx[kUartTxSize];
static volatile uint8_t g_tx_head, g_tx_tail;
static volatile uint16_t g_rx_dropped;

ISR(USART_RX_vect) {
  uint8_t status = UCSR0A;
  uint8_t byte = UDR0;
  uint8_t next = (uint8_t)((g_rx_head + 1u) & (kUartRxSize - 1u));
  if ((status & ((1u << FE0) | (1u << DOR0))) || next == g_rx_tail) {
    if (g_rx_dropped != 0xFFFFu) g_rx_dropped++;
    if (next == g_rx_tail) return;
  }
  g_rx[g_rx_head] = byte;
  g_rx_head = next;
}

ISR(USART_UDRE_vect) {
  if (g_tx_tail == g_tx_head) {
    UCSR0B &= (uint8_t) ~(1u << UDRIE0);
    return;
  }
  UDR0 = g_tx[g_tx_tail];
  g_tx_tail = (uint8_t)((g_tx_tail + 1u) & (kUartTxSize - 1u));
}

void UartInit(void) {
  UBRR0H = (uint8_t)(kBoardUartUbrr >> 8);
  UBRR0L = (uint8_t)kBoardUartUbrr;
  UCSR0A = (uint8_t)(1u << U2X0);
  UCSR0C = (uint8_t)((1u << UCSZ01) | (1u << UCSZ00)); /* 8N1 */
  UCSR0B = (uint8_t)((1u << RXEN0) | (1u << TXEN0) | (1u << RXCIE0));
}

uint8_t UartRead(uint8_t* byte) {
  uint8_t got = 0;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    if (g_rx_tail != g_rx_head) {
      *byte = g_rx[g_rx_tail];
      g_rx_tail = (uint8_t)((g_rx_tail + 1u) & (kUartRxSize - 1u));
      got = 1;
    }
  }
  return got;
}

uint8_t UartWrite(const uint8_t* data, uint8_t len) {
  uint8_t i, head, used;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    head = g_tx_head;
    used = (uint8_t)((head - g_tx_tail) & (kUartTxSize - 1u));
  }
  if ((uint16_t)used + len > kUartTxSize - 1u) return 0;
  for (i = 0; i < len; ++i) {
    g_tx[head] = data[i];
    head = (uint8_t)((head + 1u) & (kUartTxSize - 1u));
  }
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) {
    g_tx_head = head;
    UCSR0B |= (uint8_t)(1u << UDRIE0);
  }
  return 1;
}

uint16_t UartRxDropped(void) {
  uint16_t n;
  ATOMIC_BLOCK(ATOMIC_RESTORESTATE) { n = g_rx_dropped; }
  return n;
}
