// The Bend Labs two-axis ADS as an I2C slave on the simulated ATmega328P's
// TWI (simavr avr_twi IRQs, the pattern of simavr's parts/i2c_eeprom.c).
// It speaks the format the firmware expects (clients/limb_firmware/
// bend_sensor.h): address 0x13, 5-byte write frames [command, 4 args]
// (0x05 = POLLED_MODE, arg0 = 1 on), 5-byte reads
// [0x00 SAMPLE, x lo, x hi, y lo, y hi] with int16 angles in 1/32 degree.
// The sample is latched when the master addresses the sensor for reading.
// `set_dead(true)` stops acknowledging the address (a disconnected sensor);
// `set_bad_data(true)` answers reads with packet type 0x01 (a firmware
// version packet where a sample is expected).
#pragma once

#include <array>
#include <cstdint>

#include "sim_avr.h"
#include "sim_irq.h"

namespace cosafe::limb_fil {

inline constexpr uint8_t kAdsAddress = 0x13;
inline constexpr int kAdsFrameSize = 5;
inline constexpr uint8_t kAdsCmdPolledMode = 0x05;
inline constexpr uint8_t kAdsPacketSample = 0x00;
inline constexpr uint8_t kAdsPacketFwVersion = 0x01;
inline constexpr double kAdsLsbPerDeg = 32.0;

struct AdsStats {
  uint64_t reads = 0;   // completed SLA+R transactions
  uint64_t writes = 0;  // complete 5-byte write frames
  uint64_t nacked = 0;  // addressings refused while dead
  uint64_t polled_mode_on = 0;
};

class AdsEmulator {
 public:
  // Connects to TWI 0 of `avr`; the object must outlive the simulation.
  void Attach(avr_t* avr);
  // The angles the next read returns, degrees (clamped to the int16 range).
  void SetAngles(double theta_x_deg, double theta_y_deg);
  void set_dead(bool dead) { dead_ = dead; }
  void set_bad_data(bool bad) { bad_data_ = bad; }
  bool polled_mode() const { return polled_mode_; }
  const AdsStats& stats() const { return stats_; }

  // Encodes one angle as the ADS's int16 (1/32 degree), saturating.
  static int16_t EncodeAngle(double deg);

 private:
  static void OnTwiOutput(avr_irq_t* irq, uint32_t value, void* param);
  void Handle(uint32_t value);
  void Reply(uint8_t msg, uint8_t data);

  avr_irq_t* irq_ = nullptr;
  bool dead_ = false;
  bool bad_data_ = false;
  bool polled_mode_ = false;
  uint8_t selected_ = 0;  // SLA byte of the current transaction, 0 = not us
  int index_ = 0;
  std::array<uint8_t, kAdsFrameSize> write_frame_{};
  std::array<uint8_t, kAdsFrameSize> read_frame_{};
  int16_t x_raw_ = 0, y_raw_ = 0;
  AdsStats stats_;
};

}  // namespace cosafe::limb_fil
