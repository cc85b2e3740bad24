// The limb firmware in the loop: limb_firmware.elf on a simulated
// ATmega328P (cosafe-limb-fil, simavr, real time) talked to over its pty
// exactly as the limb gateway talks to /dev/ttyACM0. Checks DEVICE_INFO in
// answer to HELLO, the 50 Hz SENSOR stream, COMMANDs applied through
// LimbGuard (duty cap) bending the simulated limb, and that every coil is
// off within the 200 ms command timeout (+ one 100 ms STATUS period) once
// the commands stop, including when the commanding process is SIGKILLed;
// also HEARTBEAT -> STATUS, HELLO -> all off, dead and lying sensors (coils
// held off), corrupted frames (rejected, counted) and a firmware hang (the
// watchdog resets the MCU, the coils go off, the reset cause says so).
// Coil-off times come from the FIL's --log-duties CSV (duties read back
// from the pins, CLOCK_MONOTONIC ms), so they are the hardware's view. The
// bounds assume the FIL keeps real time (it needs ~5 % of a core).
#include <fcntl.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <string>
#include <vector>

#include "gtest/gtest.h"
#include "libs/limb_protocol/limb_guard.h"
#include "libs/limb_protocol/limb_protocol.h"
#include "tests/clients/limb_firmware/fil_fixture.h"

namespace cosafe::limb_fil_test {
namespace {

TEST_F(LimbFilTest, HelloAnswersDeviceInfo) {
  Start({"--device-id", "0xC05AFE01"});
  LimbMessage hello{};
  hello.type = LIMB_MSG_HELLO;
  hello.body.hello.nonce = 0x5EED1234u;
  ASSERT_TRUE(SendMessage(fd_, &hello, &seq_));
  LimbMessage info{};
  ASSERT_TRUE(NextOfType(LIMB_MSG_DEVICE_INFO, &info, 2000));
  const LimbDeviceInfoMsg& d = info.body.device_info;
  EXPECT_EQ(d.fw_major, 1);
  EXPECT_EQ(d.fw_minor, 0);
  EXPECT_EQ(d.fw_patch, 0);
  EXPECT_EQ(d.protocol_version, kLimbProtocolVersion);
  EXPECT_EQ(d.nonce, 0x5EED1234u);
  EXPECT_EQ(d.device_id, 0xC05AFE01u);
  EXPECT_EQ(d.sensor_period_ms, 20);
  EXPECT_EQ(d.command_timeout_ms, kLimbGuardCommandTimeoutMs);
  EXPECT_EQ(d.max_duty_permille, kLimbGuardMaxDutyPermille);
  EXPECT_EQ(d.max_on_time_100ms, kLimbGuardMaxOnTimeMs / 100);
  EXPECT_EQ(d.reset_cause, LIMB_RESET_POWER_ON);

  // HEARTBEAT is answered with STATUS: 20 Hz of heartbeats on top of the
  // 10 Hz STATUS stream give ~30 STATUS messages in a second.
  LimbMessage beat{};
  beat.type = LIMB_MSG_HEARTBEAT;
  int statuses = 0;
  const double t_end = MonotonicMs() + 1000;
  double next_beat = MonotonicMs();
  LimbMessage m{};
  while (MonotonicMs() < t_end) {
    if (MonotonicMs() >= next_beat) {
      beat.body.heartbeat.host_time_ms = static_cast<uint32_t>(MonotonicMs());
      ASSERT_TRUE(SendMessage(fd_, &beat, &seq_));
      next_beat += 50;
    }
    if (Next(&m, std::max(1.0, next_beat - MonotonicMs())) && m.type == LIMB_MSG_STATUS) {
      ++statuses;
      EXPECT_EQ(m.body.status.duty_permille[0], 0);  // HEARTBEAT keeps nothing on
    }
  }
  EXPECT_GE(statuses, 25);
  EXPECT_LE(statuses, 34);
}

TEST_F(LimbFilTest, SensorStreamsAtFiftyHertz) {
  Start();
  LimbMessage m{};
  ASSERT_TRUE(NextOfType(LIMB_MSG_SENSOR, &m, 2000));
  const double t_end = MonotonicMs() + 2000;
  int count = 0, not_ok = 0;
  uint32_t first_time = m.body.sensor.device_time_ms, last_time = first_time;
  while (MonotonicMs() < t_end) {
    if (!Next(&m, t_end - MonotonicMs())) break;
    if (m.type != LIMB_MSG_SENSOR) continue;
    ++count;
    if (m.body.sensor.sensor_status != LIMB_SENSOR_OK) ++not_ok;
    last_time = m.body.sensor.device_time_ms;
    EXPECT_LT(std::hypot(m.body.sensor.theta_x_mdeg, m.body.sensor.theta_y_mdeg), 5000.0);  // at rest
  }
  std::printf("SENSOR messages in 2 s: %d\n", count);
  EXPECT_GE(count, 90);
  EXPECT_LE(count, 110);
  EXPECT_EQ(not_ok, 0);
  // The device clock advances 20 ms per sample.
  EXPECT_NEAR(static_cast<double>(last_time - first_time) / count, 20.0, 1.0);
}

TEST_F(LimbFilTest, CommandIsCappedBendsTheLimbAndTimesOut) {
  Start();
  LimbMessage m{};
  ASSERT_TRUE(NextOfType(LIMB_MSG_SENSOR, &m, 2000));
  const double start_norm_deg = std::hypot(m.body.sensor.theta_x_mdeg, m.body.sensor.theta_y_mdeg) / 1e3;

  // up + right at 100 % (above the 90 % cap), 1000 ms timeout (the
  // firmware's own 200 ms applies), a command every 50 ms for 3.5 s.
  LimbMessage cmd = Command(1000, 0, 0, 1000, 1000);
  LimbStatusMsg last_status{};
  bool have_status = false;
  uint16_t last_cmd_seq = 0;
  LimbSensorMsg last_sensor{};
  double t_last_cmd = 0;
  const double t_end = MonotonicMs() + 3500;
  double next_cmd = MonotonicMs();
  while (MonotonicMs() < t_end) {
    if (MonotonicMs() >= next_cmd) {
      last_cmd_seq = seq_;
      ASSERT_TRUE(SendMessage(fd_, &cmd, &seq_));
      t_last_cmd = MonotonicMs();
      next_cmd += 50;
    }
    if (!Next(&m, std::max(1.0, next_cmd - MonotonicMs()))) continue;
    if (m.type == LIMB_MSG_STATUS) {
      last_status = m.body.status;
      have_status = true;
    } else if (m.type == LIMB_MSG_SENSOR) {
      last_sensor = m.body.sensor;
    }
  }
  ASSERT_TRUE(have_status);
  EXPECT_EQ(last_status.duty_permille[0], kLimbGuardMaxDutyPermille);
  EXPECT_EQ(last_status.duty_permille[1], 0);
  EXPECT_EQ(last_status.duty_permille[2], 0);
  EXPECT_EQ(last_status.duty_permille[3], kLimbGuardMaxDutyPermille);
  EXPECT_TRUE(last_status.fault_flags & LIMB_DEV_FAULT_DUTY_CAPPED);
  EXPECT_FALSE(last_status.fault_flags & LIMB_DEV_FAULT_COMMAND_TIMEOUT);
  EXPECT_FALSE(last_status.fault_flags & LIMB_DEV_FAULT_SENSOR);
  EXPECT_LE(static_cast<uint16_t>(last_cmd_seq - last_status.last_command_seq), 2);
  EXPECT_GT(last_status.on_time_100ms[0], 20);  // on for more than 2 s

  // The pins: OCR = round(900 * 256 / 1000) - 1 = 229 -> 230 / 256 = 898 permille.
  const std::vector<DutyRow> rows = ReadDutyLog(log_);
  ASSERT_FALSE(rows.empty());
  const DutyRow& on = rows.back();
  EXPECT_EQ(on.permille, (std::array<int, 4>{898, 0, 0, 898}));

  // The limb bent towards up (theta_y > 0) and right (theta_x > 0).
  ASSERT_EQ(last_sensor.sensor_status, LIMB_SENSOR_OK);
  const double end_norm_deg = std::hypot(last_sensor.theta_x_mdeg, last_sensor.theta_y_mdeg) / 1e3;
  EXPECT_GT(end_norm_deg, start_norm_deg + 10.0);
  EXPECT_GT(last_sensor.theta_x_mdeg, 5000);
  EXPECT_GT(last_sensor.theta_y_mdeg, 5000);

  // No more commands: every coil off within 200 ms (+ 100 ms) of the last.
  const double t_off = FirstAllOffAfter(t_last_cmd, 2000);
  ASSERT_GT(t_off, 0) << "the coils never went off";
  std::printf("bend %.1f -> %.1f deg; coils off %.1f ms after the last COMMAND\n", start_norm_deg,
              end_norm_deg, t_off - t_last_cmd);
  EXPECT_LE(t_off - t_last_cmd, kLimbGuardCommandTimeoutMs + 100.0);
  EXPECT_GE(t_off - t_last_cmd, kLimbGuardCommandTimeoutMs - 50.0);  // the timeout did it, not something else
  // ... and STATUS says so.
  bool saw_timeout_status = false;
  const double t_status_end = MonotonicMs() + 1000;
  while (!saw_timeout_status && NextOfType(LIMB_MSG_STATUS, &m, t_status_end - MonotonicMs())) {
    const LimbStatusMsg& s = m.body.status;
    saw_timeout_status = (s.fault_flags & LIMB_DEV_FAULT_COMMAND_TIMEOUT) && s.duty_permille[0] == 0 &&
                         s.duty_permille[1] == 0 && s.duty_permille[2] == 0 && s.duty_permille[3] == 0;
  }
  EXPECT_TRUE(saw_timeout_status);
}

TEST_F(LimbFilTest, CoilsGoOffWhenTheCommandingProcessIsKilled) {
  Start();
  // A separate process (standing in for the gateway) streams COMMANDs at
  // 50 Hz on its own file descriptor until it is SIGKILLed.
  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    const int fd = open(link_.c_str(), O_WRONLY | O_NOCTTY);
    if (fd < 0) _exit(1);
    uint16_t seq = 0;
    LimbMessage cmd = Command(0, 800, 800, 0, 200);
    for (;;) {
      SendMessage(fd, &cmd, &seq);
      usleep(20000);
    }
  }
  // The coils come on ...
  bool on = false;
  const double t_on_deadline = MonotonicMs() + 3000;
  while (!on && MonotonicMs() < t_on_deadline) {
    const std::vector<DutyRow> rows = ReadDutyLog(log_);
    on = !rows.empty() && rows.back().permille == std::array<int, 4>{0, 801, 801, 0};
    SleepMs(20);
  }
  SleepMs(1000);
  {
    const std::vector<DutyRow> rows = ReadDutyLog(log_);
    ASSERT_TRUE(on && !rows.empty() && rows.back().permille == (std::array<int, 4>{0, 801, 801, 0}))
        << "the streamed command never reached the coils";
  }
  // ... and go off within 200 ms (+ 100 ms) of the kill.
  const double t_kill = MonotonicMs();
  ASSERT_EQ(kill(child, SIGKILL), 0);
  int status = 0;
  waitpid(child, &status, 0);
  const double t_off = FirstAllOffAfter(t_kill - 30.0, 2000);
  ASSERT_GT(t_off, 0) << "the coils never went off";
  std::printf("coils off %.1f ms after SIGKILL of the commanding process\n", t_off - t_kill);
  EXPECT_LE(t_off - t_kill, kLimbGuardCommandTimeoutMs + 100.0);
}

TEST_F(LimbFilTest, DeadSensorIsReportedAndHoldsTheCoilsOff) {
  Start({"--sensor-dead"});
  LimbMessage m{};
  ASSERT_TRUE(NextOfType(LIMB_MSG_SENSOR, &m, 2000));
  EXPECT_EQ(m.body.sensor.sensor_status, LIMB_SENSOR_NO_ANSWER);
  LimbMessage cmd = Command(500, 0, 0, 0, 200);
  const double t_end = MonotonicMs() + 600;
  int sensors = 0;
  LimbStatusMsg last_status{};
  bool have_status = false;
  while (MonotonicMs() < t_end) {
    ASSERT_TRUE(SendMessage(fd_, &cmd, &seq_));
    const double t_slot = MonotonicMs() + 50;
    while (MonotonicMs() < t_slot && Next(&m, t_slot - MonotonicMs())) {
      if (m.type == LIMB_MSG_SENSOR) {
        ++sensors;
        EXPECT_EQ(m.body.sensor.sensor_status, LIMB_SENSOR_NO_ANSWER);
      } else if (m.type == LIMB_MSG_STATUS) {
        last_status = m.body.status;
        have_status = true;
      }
    }
  }
  EXPECT_GE(sensors, 24);  // the stream keeps its rate with a dead sensor: 30 in 600 ms
  ASSERT_TRUE(have_status);
  EXPECT_TRUE(last_status.fault_flags & LIMB_DEV_FAULT_SENSOR);
  EXPECT_EQ(last_status.duty_permille[0], 0);
  for (const DutyRow& r : ReadDutyLog(log_)) EXPECT_TRUE(r.AllOff());
}

TEST_F(LimbFilTest, BadSensorDataIsReportedAndHoldsTheCoilsOff) {
  Start({"--sensor-bad-data"});
  LimbMessage m{};
  ASSERT_TRUE(NextOfType(LIMB_MSG_SENSOR, &m, 2000));
  EXPECT_EQ(m.body.sensor.sensor_status, LIMB_SENSOR_BAD_DATA);
  Stream(Command(0, 500, 0, 0, 200), 300);
  ASSERT_TRUE(NextOfType(LIMB_MSG_STATUS, &m, 500));
  EXPECT_TRUE(m.body.status.fault_flags & LIMB_DEV_FAULT_SENSOR);
  for (const DutyRow& r : ReadDutyLog(log_)) EXPECT_TRUE(r.AllOff());
}

// Line noise: garbage and a frame with a bad CRC are rejected and counted,
// the decoder resynchronises at the next 0x00, the next valid frame works.
TEST_F(LimbFilTest, CorruptFramesAreRejectedAndCounted) {
  Start();
  LimbMessage cmd = Command(0, 300, 0, 0, 200);
  uint8_t frame[kLimbMaxFrame];
  cmd.seq = seq_++;
  const size_t n = LimbEncode(&cmd, frame, sizeof frame);
  ASSERT_GT(n, 4u);
  frame[2] ^= 0x40;  // one flipped bit: CRC mismatch
  const uint8_t garbage[] = {0x13, 0x37, 0xFF, 0x42, 0x00};
  ASSERT_EQ(write(fd_, garbage, sizeof garbage), static_cast<ssize_t>(sizeof garbage));
  ASSERT_EQ(write(fd_, frame, n), static_cast<ssize_t>(n));
  const double t_end = MonotonicMs() + 600;
  LimbMessage m{};
  LimbStatusMsg status{};
  bool rejected_seen = false;
  while (MonotonicMs() < t_end && NextOfType(LIMB_MSG_STATUS, &m, t_end - MonotonicMs())) {
    status = m.body.status;
    if (status.rx_rejected >= 2) rejected_seen = true;
    if (rejected_seen) break;
  }
  ASSERT_TRUE(rejected_seen) << "rx_rejected " << status.rx_rejected;
  EXPECT_EQ(status.rx_rejected, 2);
  EXPECT_TRUE(status.fault_flags & LIMB_DEV_FAULT_RX_ERROR);
  EXPECT_EQ(status.duty_permille[1], 0);  // the corrupted command was not applied
  Stream(cmd, 300);
  EXPECT_EQ(LastDuties(), (std::array<int, 4>{0, 301, 0, 0}));
}

// The sensor dies while a coil is on: the firmware turns it off at once,
// although the gateway keeps commanding.
TEST_F(LimbFilTest, SensorFailureTurnsTheCoilsOffUnderCommand) {
  Start({"--sensor-dead-after", "2.0"});
  LimbMessage cmd = Command(0, 0, 0, 500, 200);
  Stream(cmd, 600);
  ASSERT_EQ(LastDuties(), (std::array<int, 4>{0, 0, 0, 500}));
  LimbMessage m{};
  bool saw_dead = false;
  const double t_end = MonotonicMs() + 3000;
  while (!saw_dead && MonotonicMs() < t_end) {
    ASSERT_TRUE(SendMessage(fd_, &cmd, &seq_));
    const double t_slot = MonotonicMs() + 20;
    while (MonotonicMs() < t_slot && Next(&m, t_slot - MonotonicMs())) {
      if (m.type == LIMB_MSG_SENSOR && m.body.sensor.sensor_status == LIMB_SENSOR_NO_ANSWER) saw_dead = true;
    }
  }
  ASSERT_TRUE(saw_dead);
  const double t_dead = MonotonicMs();
  Stream(cmd, 300);  // still commanding
  EXPECT_EQ(LastDuties(), (std::array<int, 4>{0, 0, 0, 0}));
  const double t_off = FirstAllOffAfter(t_dead - 100, 100);
  ASSERT_GT(t_off, 0);
  EXPECT_LE(t_off - t_dead, 50.0);
}

TEST_F(LimbFilTest, HelloSwitchesEveryCoilOff) {
  Start();
  Stream(Command(0, 0, 600, 0, 200), 500);
  ASSERT_EQ(LastDuties(), (std::array<int, 4>{0, 0, 602, 0}));
  LimbMessage hello{};
  hello.type = LIMB_MSG_HELLO;
  hello.body.hello.nonce = 7;
  const double t_hello = MonotonicMs();
  ASSERT_TRUE(SendMessage(fd_, &hello, &seq_));
  LimbMessage info{};
  ASSERT_TRUE(NextOfType(LIMB_MSG_DEVICE_INFO, &info, 1000));
  const double t_off = FirstAllOffAfter(t_hello, 1000);
  ASSERT_GT(t_off, 0);
  std::printf("coils off %.1f ms after HELLO\n", t_off - t_hello);
  EXPECT_LE(t_off - t_hello, 50.0);  // at once, not by the 200 ms timeout
}

// A firmware hang with the coils on (a test build hangs on up duty 777):
// the hardware timers keep the PWM going, the 250 ms watchdog resets the
// MCU, the reset turns every coil off and the firmware comes back.
TEST_F(LimbFilTest, WatchdogResetsAHungFirmwareAndTheCoilsGoOff) {
  Start({}, COSAFE_LIMB_FIRMWARE_HANG_ELF);
  Stream(Command(600, 0, 0, 0, 200), 300);
  ASSERT_EQ(LastDuties(), (std::array<int, 4>{602, 0, 0, 0}));
  LimbMessage hang = Command(777, 0, 0, 0, 200);
  const double t_hang = MonotonicMs();
  ASSERT_TRUE(SendMessage(fd_, &hang, &seq_));
  const double t_off = FirstAllOffAfter(t_hang, 2000);
  ASSERT_GT(t_off, 0) << "the coils never went off";
  std::printf("coils off %.1f ms after the firmware hung\n", t_off - t_hang);
  // The hung loop kept 777 on: the guard's 200 ms timeout could not act,
  // only the watchdog (256 ms: 32768 cycles of the 128 kHz oscillator).
  bool saw_hang_duty = false;
  for (const DutyRow& r : ReadDutyLog(log_)) {
    if (r.wall_ms >= t_hang && r.permille == std::array<int, 4>{777, 0, 0, 0}) saw_hang_duty = true;
  }
  EXPECT_TRUE(saw_hang_duty);
  EXPECT_GE(t_off - t_hang, 150.0);  // not immediate (a simulator running behind catches up faster)
  EXPECT_LE(t_off - t_hang, 256.0 + 60.0);
  // The firmware is back: SENSOR again, with the device clock restarted.
  LimbMessage m{};
  ASSERT_TRUE(NextOfType(LIMB_MSG_SENSOR, &m, 2000));
  EXPECT_LT(m.body.sensor.device_time_ms, 1000u);
  LimbMessage hello{};
  hello.type = LIMB_MSG_HELLO;
  ASSERT_TRUE(SendMessage(fd_, &hello, &seq_));
  ASSERT_TRUE(NextOfType(LIMB_MSG_DEVICE_INFO, &m, 1000));
  std::printf("reset cause after the watchdog reset: %d\n", m.body.device_info.reset_cause);
  EXPECT_EQ(m.body.device_info.reset_cause, LIMB_RESET_WATCHDOG);
}

}  // namespace
}  // namespace cosafe::limb_fil_test
