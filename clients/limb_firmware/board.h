/* Pin map and clocking of the limb firmware's board: an Arduino UNO
 * (ATmega328P at 16 MHz, thesis §3.7, Fig. 3.6) driving the four SMA coils
 * of the soft limb and reading its two-axis bend sensor.
 *
 * Coils, in protocol order [up, down, left, right], one hardware PWM output
 * each (Timers 0 and 2, fast PWM, TOP = 0xFF, prescaler 64: 976.6 Hz):
 *   up     OC0A  PD6  (Arduino D6)
 *   down   OC0B  PD5  (Arduino D5)
 *   left   OC2A  PB3  (Arduino D11)
 *   right  OC2B  PD3  (Arduino D3)
 * Timer 1 is the 1 kHz millisecond clock (CTC), so no coil shares a timer
 * with the clock. A duty of 0 disconnects the compare output and drives the
 * pin low (fast PWM with OCR = 0 would still give a 1/256 pulse).
 *
 * MOSFET gate wiring, per coil (low-side switch):
 *   Arduino pin --[220 R]--+-- gate of a logic-level N-MOSFET (IRLZ44N or
 *                          |   IRLB8721, fully on at Vgs = 5 V)
 *                       [10 k]  gate-to-source pull-down: the gate is held
 *                          |    low while the AVR is in reset or its pins
 *                         GND   are still inputs, so every coil is off at
 *                               power-up before the firmware runs
 *   SMA supply (+) -- coil -- drain;  source -- GND (common with the UNO)
 *   Schottky flyback diode (1N5819) across each coil, cathode to supply (+).
 *
 * Bend sensor (Bend Labs two-axis ADS) on the TWI bus: SDA = PC4 (A4),
 * SCL = PC5 (A5), 100 kHz; the ADS board carries the pull-ups.
 * Serial: USART0 (PD0 RX, PD1 TX) through the UNO's USB bridge
 * (/dev/ttyACM0 on the lab PC), 115200 8N1 with U2X (UBRR = 16: 117647
 * baud, +2.1 %, the same setting as the Arduino core). */
#ifndef COSAFE_CLIENTS_LIMB_FIRMWARE_BOARD_H_
#define COSAFE_CLIENTS_LIMB_FIRMWARE_BOARD_H_

#include <avr/io.h>

#ifndef F_CPU
#error "F_CPU must be defined (16000000UL on the Arduino UNO)"
#endif

#define kBoardFwMajor 1
#define kBoardFwMinor 0
#define kBoardFwPatch 0

/* Coil outputs: data direction, port and pin of each, in protocol order. */
#define kBoardCoilUpDdr DDRD
#define kBoardCoilUpPort PORTD
#define kBoardCoilUpBit PD6
#define kBoardCoilDownDdr DDRD
#define kBoardCoilDownPort PORTD
#define kBoardCoilDownBit PD5
#define kBoardCoilLeftDdr DDRB
#define kBoardCoilLeftPort PORTB
#define kBoardCoilLeftBit PB3
#define kBoardCoilRightDdr DDRD
#define kBoardCoilRightPort PORTD
#define kBoardCoilRightBit PD3

#define kBoardUartBaud 115200UL
#define kBoardUartUbrr 16 /* F_CPU / (8 * baud) - 1, U2X */
#define kBoardTwiHz 100000UL
#define kBoardTwiTwbr ((F_CPU / kBoardTwiHz - 16) / 2) /* 72, prescaler 1 */

/* Timer 1, CTC, prescaler 64: 16 MHz / 64 / 250 = 1 kHz. */
#define kBoardClockOcr1a 249

#endif /* COSAFE_CLIENTS_LIMB_FIRMWARE_BOARD_H_ */
