// The FIL's pin read-back (coil_readback.h) on hand-built register images:
// the ATmega328P data sheet's fast-PWM duty (OCR + 1) / 256, outputs that
// are inputs or disconnected, and the round trip of every permille through
// the firmware's OCR mapping (board.h / coils.c), computed here on its own.
#include "clients/limb_firmware/fil/coil_readback.h"

#include <array>
#include <cmath>
#include <cstdint>

#include "gtest/gtest.h"

namespace cosafe::limb_fil {
namespace {

constexpr uint8_t kFastPwm = 0x03;  // WGMn1:WGMn0
constexpr uint8_t kClk64T0 = 0x03;  // Timer 0 CS01|CS00
constexpr uint8_t kClk64T2 = 0x04;  // Timer 2 CS22

struct Image {
  std::array<uint8_t, 0x100> data{};
  Image() {
    data[kAddrDdrd] = (1u << 6) | (1u << 5) | (1u << 3);
    data[kAddrDdrb] = 1u << 3;
    data[kAddrTccr0a] = kFastPwm;
    data[kAddrTccr2a] = kFastPwm;
    data[kAddrTccr0b] = kClk64T0;
    data[kAddrTccr2b] = kClk64T2;
  }
};

// The firmware's mapping, written out independently: p > 0 -> round(p * 0.256) - 1.
uint8_t FirmwareOcr(int permille) {
  const long ocr = std::lround(permille * 0.256) - 1;
  return static_cast<uint8_t>(ocr < 0 ? 0 : ocr);
}

TEST(CoilReadbackTest, AllOffAfterInit) {
  Image img;
  EXPECT_EQ(DutiesToPermille(ReadCoilDuties(img.data.data())), (std::array<int, 4>{0, 0, 0, 0}));
}

TEST(CoilReadbackTest, NonInvertingFastPwmPerChannel) {
  Image img;
  img.data[kAddrTccr0a] |= 0x80 | 0x20;  // COM0A1, COM0B1
  img.data[kAddrTccr2a] |= 0x80 | 0x20;  // COM2A1, COM2B1
  img.data[kAddrOcr0a] = 255;            // up: 256/256
  img.data[kAddrOcr0b] = 127;            // down: 128/256
  img.data[kAddrOcr2a] = 63;             // left: 64/256
  img.data[kAddrOcr2b] = 0;              // right: 1/256
  const auto d = ReadCoilDuties(img.data.data());
  EXPECT_DOUBLE_EQ(d[0], 1.0);
  EXPECT_DOUBLE_EQ(d[1], 0.5);
  EXPECT_DOUBLE_EQ(d[2], 0.25);
  EXPECT_DOUBLE_EQ(d[3], 1.0 / 256.0);
}

TEST(CoilReadbackTest, InvertingAndDisconnectedAndInputs) {
  Image img;
  img.data[kAddrTccr0a] |= 0xC0;   // up: inverting
  img.data[kAddrOcr0a] = 191;      // (255 - 191) / 256 = 0.25
  img.data[kAddrPortd] = 1u << 5;  // down: disconnected, pin driven high
  img.data[kAddrTccr2a] |= 0x20;   // right: connected ...
  img.data[kAddrOcr2b] = 100;
  img.data[kAddrDdrd] &= static_cast<uint8_t>(~(1u << 3));  // ... but the pin is an input
  const auto d = ReadCoilDuties(img.data.data());
  EXPECT_DOUBLE_EQ(d[0], 0.25);
  EXPECT_DOUBLE_EQ(d[1], 1.0);
  EXPECT_DOUBLE_EQ(d[2], 0.0);
  EXPECT_DOUBLE_EQ(d[3], 0.0);
}

TEST(CoilReadbackTest, StoppedTimerGivesThePortLevel) {
  Image img;
  img.data[kAddrTccr0a] |= 0x80;
  img.data[kAddrOcr0a] = 200;
  img.data[kAddrTccr0b] = 0;  // no clock
  EXPECT_DOUBLE_EQ(ReadCoilDuties(img.data.data())[0], 0.0);
}

TEST(CoilReadbackTest, EveryPermilleRoundTripsWithinHalfAStep) {
  // 8-bit PWM steps by 1/256 = 3.9 permille; the shortest pulse is one step.
  {
    Image img;
    img.data[kAddrTccr2a] |= 0x80;
    img.data[kAddrOcr2a] = FirmwareOcr(1);
    EXPECT_EQ(DutiesToPermille(ReadCoilDuties(img.data.data()))[2], 4);
  }
  for (int p = 2; p <= 1000; ++p) {
    Image img;
    img.data[kAddrTccr2a] |= 0x80;  // left
    img.data[kAddrOcr2a] = FirmwareOcr(p);
    const int back = DutiesToPermille(ReadCoilDuties(img.data.data()))[2];
    EXPECT_LE(std::abs(back - p), 2) << "permille " << p;
  }
}

}  // namespace
}  // namespace cosafe::limb_fil
