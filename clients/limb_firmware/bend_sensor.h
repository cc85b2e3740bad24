/* The Bend Labs two-axis Angular Displacement Sensor (ADS, "Digital Flex
 * Sensor - 2-Axis, 4 Inch", thesis §3.7) read in polled mode over TWI.
 *
 * I2C protocol as implemented here (after Bend Labs' public two-axis driver
 * ads_two_axis.c / ads_hal and the SparkFun ADS Arduino library; Bend Labs
 * publishes no register map, the sensor speaks fixed 5-byte frames):
 *   address      0x13 (7-bit; the ADS factory default)
 *   write frame  5 bytes: [command, arg0, arg1, arg2, arg3], unused args 0.
 *                This firmware sends only POLLED_MODE = 0x05 with arg0 = 1
 *                ("sample on every read, no data-ready interrupt"), once
 *                after boot and again after any failed transfer.
 *   read frame   5 bytes: [packet type, x lo, x hi, y lo, y hi];
 *                packet type 0x00 = SAMPLE; x and y are int16 little endian
 *                in 1/32 degree (axis 0 = theta_x, axis 1 = theta_y), so
 *                theta_mdeg = raw * 1000 / 32 = raw * 125 / 4.
 * A read that is NACKed or does not finish within kBendSensorTimeoutMs is
 * LIMB_SENSOR_NO_ANSWER; a packet type other than SAMPLE or an angle beyond
 * +-kBendSensorMaxAbsDeg is LIMB_SENSOR_BAD_DATA. The firmware emulator
 * (fil/ads_emulator.h) answers exactly this format. */
#ifndef COSAFE_CLIENTS_LIMB_FIRMWARE_BEND_SENSOR_H_
#define COSAFE_CLIENTS_LIMB_FIRMWARE_BEND_SENSOR_H_

#include <stdint.h>

#include "libs/limb_protocol/limb_protocol.h"

#define kBendSensorAddress 0x13
#define kBendSensorFrameSize 5
#define kBendSensorCmdPolledMode 0x05
#define kBendSensorPacketSample 0x00
#define kBendSensorLsbPerDeg 32
#define kBendSensorMaxAbsDeg 180
#define kBendSensorTimeoutMs 5u

void BendSensorInit(void);
/* Starts one sample at `now_ms` (re-arming polled mode first when needed).
 * Returns 0 when a sample is still in progress. */
uint8_t BendSensorStart(uint32_t now_ms);
/* Advances the sample; returns 1 once it finished (successfully or not)
 * and fills `out` (device_time_ms = the start time), else 0. */
uint8_t BendSensorPoll(uint32_t now_ms, LimbSensorMsg* out);

#endif /* COSAFE_CLIENTS_LIMB_FIRMWARE_BEND_SENSOR_H_ */
