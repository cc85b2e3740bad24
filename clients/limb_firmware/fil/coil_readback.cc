#include "clients/limb_firmware/fil/coil_readback.h"

#include <cmath>

namespace cosafe::limb_fil {
namespace {

struct Channel {
  uint16_t tccra, tccrb, ocr, ddr, port;
  int com_shift;  // COMnx1:COMnx0 position in TCCRnA
  int pin;
};

// [up, down, left, right] = OC0A PD6, OC0B PD5, OC2A PB3, OC2B PD3.
constexpr std::array<Channel, 4> kChannels = {{
    {kAddrTccr0a, kAddrTccr0b, kAddrOcr0a, kAddrDdrd, kAddrPortd, 6, 6},
    {kAddrTccr0a, kAddrTccr0b, kAddrOcr0b, kAddrDdrd, kAddrPortd, 4, 5},
    {kAddrTccr2a, kAddrTccr2b, kAddrOcr2a, kAddrDdrb, kAddrPortb, 6, 3},
    {kAddrTccr2a, kAddrTccr2b, kAddrOcr2b, kAddrDdrd, kAddrPortd, 4, 3},
}};

double ChannelDuty(const uint8_t* data, const Channel& ch) {
  const uint8_t bit = static_cast<uint8_t>(1u << ch.pin);
  if ((data[ch.ddr] & bit) == 0) return 0.0;
  const double port_level = (data[ch.port] & bit) ? 1.0 : 0.0;
  const int com = (data[ch.tccra] >> ch.com_shift) & 3;
  const bool fast_pwm = (data[ch.tccra] & 3) == 3 && (data[ch.tccrb] & 0x08) == 0;
  const bool clock_on = (data[ch.tccrb] & 7) != 0;
  if (!fast_pwm || !clock_on) return port_level;
  const double ocr = data[ch.ocr];
  if (com == 2) return (ocr + 1.0) / 256.0;
  if (com == 3) return (255.0 - ocr) / 256.0;
  return port_level;
}

}  // namespace

std::array<double, 4> ReadCoilDuties(const uint8_t* data) {
  std::array<double, 4> duty{};
  for (size_t i = 0; i < kChannels.size(); ++i) duty[i] = ChannelDuty(data, kChannels[i]);
  return duty;
}

std::array<int, 4> DutiesToPermille(const std::array<double, 4>& duty) {
  std::array<int, 4> permille{};
  for (size_t i = 0; i < duty.size(); ++i) permille[i] = static_cast<int>(std::lround(duty[i] * 1000.0));
  return permille;
}

}  // namespace cosafe::limb_fil
