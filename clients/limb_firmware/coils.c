#include "clients/limb_firmware/coils.h"

#include <avr/io.h>

#include "clients/limb_firmware/board.h"

static uint8_t DutyToOcr(uint16_t permille) {
  uint32_t ocr = ((uint32_t)permille * 256u + 500u) / 1000u;
  if (ocr == 0) return 0;
  ocr -= 1;
  return ocr > 255u ? 255u : (uint8_t)ocr;
}

void CoilsInit(void) {
  kBoardCoilUpPort &= (uint8_t) ~(1u << kBoardCoilUpBit);
  kBoardCoilDownPort &= (uint8_t) ~(1u << kBoardCoilDownBit);
  kBoardCoilLeftPort &= (uint8_t) ~(1u << kBoardCoilLeftBit);
  kBoardCoilRightPort &= (uint8_t) ~(1u << kBoardCoilRightBit);
  kBoardCoilUpDdr |= (uint8_t)(1u << kBoardCoilUpBit);
  kBoardCoilDownDdr |= (uint8_t)(1u << kBoardCoilDownBit);
  kBoardCoilLeftDdr |= (uint8_t)(1u << kBoardCoilLeftBit);
  kBoardCoilRightDdr |= (uint8_t)(1u << kBoardCoilRightBit);
  OCR0A = 0;
  OCR0B = 0;
  OCR2A = 0;
  OCR2B = 0;
  TCCR0A = (uint8_t)((1u << WGM01) | (1u << WGM00)); /* fast PWM, outputs disconnected */
  TCCR0B = (uint8_t)((1u << CS01) | (1u << CS00));   /* clk / 64 */
  TCCR2A = (uint8_t)((1u << WGM21) | (1u << WGM20));
  TCCR2B = (uint8_t)(1u << CS22); /* clk / 64 on Timer 2 */
}

void CoilsAllOff(void) {
  TCCR0A &= (uint8_t) ~((1u << COM0A1) | (1u << COM0A0) | (1u << COM0B1) | (1u << COM0B0));
  TCCR2A &= (uint8_t) ~((1u << COM2A1) | (1u << COM2A0) | (1u << COM2B1) | (1u << COM2B0));
  OCR0A = 0;
  OCR0B = 0;
  OCR2A = 0;
  OCR2B = 0;
}

void CoilsSet(const uint16_t duty_permille[kLimbNumCoils]) {
  uint8_t t0 = TCCR0A & (uint8_t) ~((1u << COM0A1) | (1u << COM0A0) | (1u << COM0B1) | (1u << COM0B0));
  uint8_t t2 = TCCR2A & (uint8_t) ~((1u << COM2A1) | (1u << COM2A0) | (1u << COM2B1) | (1u << COM2B0));
  OCR0A = DutyToOcr(duty_permille[0]);
  OCR0B = DutyToOcr(duty_permille[1]);
  OCR2A = DutyToOcr(duty_permille[2]);
  OCR2B = DutyToOcr(duty_permille[3]);
  if (duty_permille[0] > 0) t0 |= (uint8_t)(1u << COM0A1); /* non-inverting */
  if (duty_permille[1] > 0) t0 |= (uint8_t)(1u << COM0B1);
  if (duty_permille[2] > 0) t2 |= (uint8_t)(1u << COM2A1);
  if (duty_permille[3] > 0) t2 |= (uint8_t)(1u << COM2B1);
  TCCR0A = t0;
  TCCR2A = t2;
}
