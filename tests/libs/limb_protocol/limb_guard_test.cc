#include "libs/limb_protocol/limb_guard.h"

#include <gtest/gtest.h>

#include <array>
#include <cstdint>

namespace {

using Duties = std::array<uint16_t, kLimbNumCoils>;

LimbCommandMsg Command(Duties duty, uint16_t timeout_ms) {
  LimbCommandMsg c{};
  for (int i = 0; i < kLimbNumCoils; ++i) c.duty_permille[i] = duty[static_cast<size_t>(i)];
  c.timeout_ms = timeout_ms;
  return c;
}

void Send(LimbGuard& g, const LimbCommandMsg& c, uint16_t seq, uint32_t now_ms) {
  LimbGuardCommand(&g, &c, seq, now_ms);
}

Duties Tick(LimbGuard& g, uint32_t now_ms) {
  Duties out{};
  LimbGuardTick(&g, now_ms, out.data());
  for (int i = 0; i < kLimbNumCoils; ++i) EXPECT_EQ(g.applied[i], out[static_cast<size_t>(i)]);
  return out;
}

constexpr Duties kOff = {0, 0, 0, 0};

TEST(LimbGuard, DefaultsAndInitialState) {
  LimbGuardConfig c;
  LimbGuardDefaultConfig(&c);
  EXPECT_EQ(c.command_timeout_ms, 200);
  EXPECT_EQ(c.max_duty_permille, 900);
  EXPECT_EQ(c.max_on_time_ms, 15000u);
  EXPECT_EQ(c.cool_down_ms, 5000u);
  LimbGuard g;
  LimbGuardInit(&g, nullptr);
  EXPECT_EQ(g.config.command_timeout_ms, 200);
  EXPECT_EQ(Tick(g, 123), kOff);
  EXPECT_EQ(g.active_flags, 0);  // no command yet is not a timeout
}

TEST(LimbGuard, DefaultTimeoutSwitchesEverythingOffUntilTheNextCommand) {
  LimbGuard g;
  LimbGuardInit(&g, nullptr);
  const Duties d = {500, 0, 300, 10};
  Send(g, Command(d, 65535), 4, 1000);  // 200 ms config limit wins
  EXPECT_EQ(Tick(g, 1000), d);
  EXPECT_EQ(Tick(g, 1199), d);
  EXPECT_EQ(Tick(g, 1200), kOff);
  EXPECT_EQ(g.active_flags, LIMB_DEV_FAULT_COMMAND_TIMEOUT);
  // Latched: still off long after, and after the clock wrapped once.
  EXPECT_EQ(Tick(g, 1200 + 0x7FFFFFFFu), kOff);
  EXPECT_EQ(Tick(g, 1100), kOff);
  EXPECT_EQ(Tick(g, 1300), kOff);
  EXPECT_EQ(g.active_flags, LIMB_DEV_FAULT_COMMAND_TIMEOUT);
  Send(g, Command(d, 65535), 5, 1400);
  EXPECT_EQ(Tick(g, 1400), d);
  EXPECT_EQ(g.active_flags, 0);
  EXPECT_EQ(g.last_command_seq, 5);
}

TEST(LimbGuard, ShorterCommandTimeoutApplies) {
  LimbGuard g;
  LimbGuardInit(&g, nullptr);
  const Duties d = {100, 200, 300, 400};
  Send(g, Command(d, 50), 1, 5000);
  EXPECT_EQ(Tick(g, 5049), d);
  EXPECT_EQ(Tick(g, 5050), kOff);
  // A command refreshed in time keeps the coils on.
  Send(g, Command(d, 50), 2, 6000);
  for (uint32_t t = 6000; t < 7000; t += 10) {
    if (t % 40 == 0) Send(g, Command(d, 50), 3, t);
    ASSERT_EQ(Tick(g, t), d) << t;
  }
  // A command received just after the tick's clock read is not timed out.
  Send(g, Command(d, 50), 4, 8005);
  EXPECT_EQ(Tick(g, 8000), d);
}

TEST(LimbGuard, AllOffForgetsTheCommand) {
  LimbGuard g;
  LimbGuardInit(&g, nullptr);
  Send(g, Command({800, 800, 800, 800}, 1000), 1, 0);
  EXPECT_EQ(Tick(g, 10), (Duties{800, 800, 800, 800}));
  LimbGuardAllOff(&g);
  for (uint16_t a : g.applied) EXPECT_EQ(a, 0);
  EXPECT_EQ(Tick(g, 20), kOff);
  EXPECT_EQ(g.active_flags, 0);
  EXPECT_EQ(Tick(g, 500), kOff);
  EXPECT_EQ(g.active_flags, 0);  // forgotten, not timed out
}

TEST(LimbGuard, DutyCapIsAppliedAndFlagged) {
  LimbGuard g;
  LimbGuardInit(&g, nullptr);
  Send(g, Command({1000, 901, 900, 0}, 1000), 1, 0);
  EXPECT_EQ(Tick(g, 10), (Duties{900, 900, 900, 0}));
  EXPECT_EQ(g.active_flags, LIMB_DEV_FAULT_DUTY_CAPPED);
  Send(g, Command({900, 0, 0, 0}, 1000), 2, 20);
  EXPECT_EQ(Tick(g, 30), (Duties{900, 0, 0, 0}));
  EXPECT_EQ(g.active_flags, 0);
  // Sticky until the STATUS that reports it.
  LimbStatusMsg s;
  LimbGuardStatus(&g, 40, &s);
  EXPECT_EQ(s.fault_flags, LIMB_DEV_FAULT_DUTY_CAPPED);
  LimbGuardStatus(&g, 50, &s);
  EXPECT_EQ(s.fault_flags, 0);
  // A lower configured cap; an out-of-range one is clamped to full duty.
  LimbGuardConfig c;
  LimbGuardDefaultConfig(&c);
  c.max_duty_permille = 250;
  LimbGuardInit(&g, &c);
  Send(g, Command({1000, 250, 249, 0}, 1000), 1, 0);
  EXPECT_EQ(Tick(g, 0), (Duties{250, 250, 249, 0}));
  c.max_duty_permille = 5000;
  LimbGuardInit(&g, &c);
  EXPECT_EQ(g.config.max_duty_permille, kLimbDutyFull);
}

// Runs a coil at 500 permille under a command refreshed every 50 ms, with
// ticks every 10 ms from `start`; the on-time limit is 1000 ms and the
// cool-down 500 ms. Coil 1 runs at 300 but is switched off for one tick
// every 800 ms, so it never reaches the limit.
void ExpectOnTimeCycle(uint32_t start) {
  LimbGuardConfig c;
  LimbGuardDefaultConfig(&c);
  c.command_timeout_ms = 65535;
  c.max_on_time_ms = 1000;
  c.cool_down_ms = 500;
  LimbGuard g;
  LimbGuardInit(&g, &c);
  for (uint32_t dt = 0; dt <= 3000; dt += 10) {
    const uint32_t now = start + dt;
    const uint16_t coil1 = (dt % 800 == 0) ? 0 : 300;
    if (dt % 50 == 0 || dt % 800 == 0 || dt % 800 == 10) {
      Send(g, Command({500, coil1, 0, 0}, 60000), 1, now);
    }
    // On 0..999, forced off at 1000, cooling to 1500, on again 1500..2499,
    // off at 2500, cooling to 3000, on at 3000.
    const bool coil0_on = dt < 1000 || (dt >= 1500 && dt < 2500) || dt >= 3000;
    const Duties out = Tick(g, now);
    ASSERT_EQ(out[0], coil0_on ? 500 : 0) << "start " << start << " dt " << dt;
    ASSERT_EQ(out[1], coil1) << "dt " << dt;
    const bool cooling = (dt >= 1000 && dt < 1500) || (dt >= 2500 && dt < 3000);
    ASSERT_EQ(g.active_flags, cooling ? LIMB_DEV_FAULT_ON_TIME : 0) << "dt " << dt;
    if (dt == 900) {
      LimbStatusMsg s;
      LimbGuardStatus(&g, now, &s);
      EXPECT_EQ(s.on_time_100ms[0], 9);
      EXPECT_EQ(s.on_time_100ms[1], 0);  // restarted at 810
      EXPECT_EQ(s.on_time_100ms[2], 0);
    }
  }
}

TEST(LimbGuard, MaxOnTimeForcesOffThenCoolsDownThenReapplies) { ExpectOnTimeCycle(1000); }

TEST(LimbGuard, SurvivesClockWrapAround) {
  ExpectOnTimeCycle(0xFFFFFFF0u);
  ExpectOnTimeCycle(0xFFFFF000u);  // wraps during the first cool-down
  LimbGuard g;
  LimbGuardInit(&g, nullptr);
  const Duties d = {100, 0, 0, 0};
  Send(g, Command(d, 1000), 1, 0xFFFFFFF0u);
  EXPECT_EQ(Tick(g, 0xFFFFFFF0u), d);
  EXPECT_EQ(Tick(g, 0x00000010u), d);
  EXPECT_EQ(Tick(g, 0xFFFFFFF0u + 199u), d);
  EXPECT_EQ(Tick(g, 0xFFFFFFF0u + 200u), kOff);
}

TEST(LimbGuard, StatusReportsAppliedDutiesOnTimesAndStickyFaults) {
  LimbGuardConfig c;
  LimbGuardDefaultConfig(&c);
  c.max_on_time_ms = 0xFFFFFFFFu;
  LimbGuard g;
  LimbGuardInit(&g, &c);
  Send(g, Command({950, 0, 400, 1}, 1000), 77, 100);
  Tick(g, 100);
  LimbStatusMsg s;
  LimbGuardStatus(&g, 100 + 12345, &s);
  EXPECT_EQ(s.device_time_ms, 100u + 12345u);
  EXPECT_EQ(s.duty_permille[0], 900);
  EXPECT_EQ(s.duty_permille[1], 0);
  EXPECT_EQ(s.duty_permille[2], 400);
  EXPECT_EQ(s.duty_permille[3], 1);
  EXPECT_EQ(s.on_time_100ms[0], 123);
  EXPECT_EQ(s.on_time_100ms[1], 0);
  EXPECT_EQ(s.on_time_100ms[2], 123);
  EXPECT_EQ(s.last_command_seq, 77);
  EXPECT_EQ(s.rx_rejected, 0);
  EXPECT_EQ(s.fault_flags, LIMB_DEV_FAULT_DUTY_CAPPED);
  LimbGuardStatus(&g, 100 + 7000000, &s);  // saturates at 65535 * 100 ms
  EXPECT_EQ(s.on_time_100ms[0], 65535);
  // Timed out, then a new command: the next STATUS still reports the
  // timeout once.
  Tick(g, 1100);
  EXPECT_EQ(g.active_flags, LIMB_DEV_FAULT_COMMAND_TIMEOUT);
  Send(g, Command({10, 0, 0, 0}, 1000), 78, 1200);
  Tick(g, 1200);
  LimbGuardStatus(&g, 1210, &s);
  // The cap held at the tick before the first STATUS, so it stayed set.
  EXPECT_EQ(s.fault_flags, LIMB_DEV_FAULT_COMMAND_TIMEOUT | LIMB_DEV_FAULT_DUTY_CAPPED);
  EXPECT_EQ(s.last_command_seq, 78);
  LimbGuardStatus(&g, 1220, &s);
  EXPECT_EQ(s.fault_flags, 0);
}

}  // namespace
