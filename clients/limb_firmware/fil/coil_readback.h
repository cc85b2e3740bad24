// Reading the four coil duties back from the simulated ATmega328P's timer
// and port registers, as the MOSFET gates would see them (board.h pin map).
//
// A coil output's duty (fraction of time the gate is high):
//   pin not an output (DDR bit 0)             -> 0 (the gate pull-down holds it off)
//   compare output non-inverting (COM = 2), fast PWM (WGM = 3), clock on
//                                             -> (OCR + 1) / 256
//   inverting (COM = 3), same mode            -> (255 - OCR) / 256
//   compare output disconnected (COM = 0)     -> the PORT bit (0 or 1)
// Anything else (toggle mode, other waveform modes, timer stopped with the
// output connected) is reported as the PORT bit, which is what the pin
// holds until the timer runs. The firmware maps permille p > 0 to
// OCR = round(p * 256 / 1000) - 1, so round(1000 * duty) recovers p to
// within 2 permille.
#pragma once

#include <array>
#include <cstdint>

namespace cosafe::limb_fil {

// Data-space addresses (I/O address + 0x20) of the registers involved.
inline constexpr uint16_t kAddrDdrb = 0x24;
inline constexpr uint16_t kAddrPortb = 0x25;
inline constexpr uint16_t kAddrDdrd = 0x2A;
inline constexpr uint16_t kAddrPortd = 0x2B;
inline constexpr uint16_t kAddrTccr0a = 0x44;
inline constexpr uint16_t kAddrTccr0b = 0x45;
inline constexpr uint16_t kAddrOcr0a = 0x47;
inline constexpr uint16_t kAddrOcr0b = 0x48;
inline constexpr uint16_t kAddrMcusr = 0x54;
inline constexpr uint16_t kAddrTccr2a = 0xB0;
inline constexpr uint16_t kAddrTccr2b = 0xB1;
inline constexpr uint16_t kAddrOcr2a = 0xB3;
inline constexpr uint16_t kAddrOcr2b = 0xB4;

// Coil duties in [0, 1], order [up, down, left, right], from the MCU's
// data space `data` (at least 0x100 bytes: avr->data).
std::array<double, 4> ReadCoilDuties(const uint8_t* data);

// round(1000 * duty), the permille the log reports.
std::array<int, 4> DutiesToPermille(const std::array<double, 4>& duty);

}  // namespace cosafe::limb_fil
