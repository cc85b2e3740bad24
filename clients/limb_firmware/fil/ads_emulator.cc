#include "clients/limb_firmware/fil/ads_emulator.h"

#include <algorithm>
#include <cmath>

#include "avr_twi.h"
#include "sim_io.h"

namespace cosafe::limb_fil {

void AdsEmulator::Attach(avr_t* avr) {
  static const char* kNames[TWI_IRQ_COUNT] = {"8<ads.in", "32>ads.out", "8>ads.status"};
  irq_ = avr_alloc_irq(&avr->irq_pool, 0, TWI_IRQ_COUNT, kNames);
  avr_irq_register_notify(irq_ + TWI_IRQ_OUTPUT, &AdsEmulator::OnTwiOutput, this);
  const uint32_t base = AVR_IOCTL_TWI_GETIRQ(0);
  avr_connect_irq(irq_ + TWI_IRQ_INPUT, avr_io_getirq(avr, base, TWI_IRQ_INPUT));
  avr_connect_irq(avr_io_getirq(avr, base, TWI_IRQ_OUTPUT), irq_ + TWI_IRQ_OUTPUT);
}

int16_t AdsEmulator::EncodeAngle(double deg) {
  const double raw = std::round(deg * kAdsLsbPerDeg);
  return static_cast<int16_t>(std::clamp(raw, -32768.0, 32767.0));
}

void AdsEmulator::SetAngles(double theta_x_deg, double theta_y_deg) {
  x_raw_ = EncodeAngle(theta_x_deg);
  y_raw_ = EncodeAngle(theta_y_deg);
}

void AdsEmulator::OnTwiOutput(avr_irq_t* /*irq*/, uint32_t value, void* param) {
  static_cast<AdsEmulator*>(param)->Handle(value);
}

void AdsEmulator::Reply(uint8_t msg, uint8_t data) {
  avr_raise_irq(irq_ + TWI_IRQ_INPUT, avr_twi_irq_msg(msg, selected_, data));
}

void AdsEmulator::Handle(uint32_t value) {
  avr_twi_msg_irq_t v;
  v.u.v = value;
  const uint8_t msg = v.u.twi.msg;
  if (msg & TWI_COND_STOP) {
    if (selected_ && !(selected_ & 1) && index_ == kAdsFrameSize) {
      ++stats_.writes;
      if (write_frame_[0] == kAdsCmdPolledMode) {
        polled_mode_ = write_frame_[1] != 0;
        if (polled_mode_) ++stats_.polled_mode_on;
      }
    }
    selected_ = 0;
    index_ = 0;
  }
  if (msg & TWI_COND_START) {
    selected_ = 0;
    index_ = 0;
    if ((v.u.twi.addr >> 1) == kAdsAddress) {
      if (dead_) {
        ++stats_.nacked;
        return;
      }
      selected_ = v.u.twi.addr;
      if (selected_ & 1) {
        ++stats_.reads;
        const auto x = static_cast<uint16_t>(x_raw_);
        const auto y = static_cast<uint16_t>(y_raw_);
        read_frame_ = {bad_data_ ? kAdsPacketFwVersion : kAdsPacketSample, static_cast<uint8_t>(x & 0xFF),
                       static_cast<uint8_t>(x >> 8), static_cast<uint8_t>(y & 0xFF),
                       static_cast<uint8_t>(y >> 8)};
      }
      Reply(TWI_COND_ACK, 1);
    }
  }
  if (!selected_) return;
  if (msg & TWI_COND_WRITE) {
    const bool room = index_ < kAdsFrameSize;
    if (room) write_frame_[static_cast<size_t>(index_++)] = v.u.twi.data;
    Reply(TWI_COND_ACK, room ? 1 : 0);
  }
  if (msg & TWI_COND_READ) {
    const uint8_t data = index_ < kAdsFrameSize ? read_frame_[static_cast<size_t>(index_)] : 0xFF;
    ++index_;
    Reply(TWI_COND_READ, data);
  }
}

}  // namespace cosafe::limb_fil
