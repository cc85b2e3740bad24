// The firmware's maximum continuous on-time in the loop (LimbGuard rule 3,
// thesis §3.1: SMA overheats): a coil commanded on without a break is
// forced off after 15 s, although the gateway keeps commanding, STATUS
// reports LIMB_DEV_FAULT_ON_TIME, and the coil stays off for the 5 s
// cool-down. Runs ~17 s of real time.
#include <array>
#include <cstdio>
#include <vector>

#include "gtest/gtest.h"
#include "libs/limb_protocol/limb_guard.h"
#include "libs/limb_protocol/limb_protocol.h"
#include "tests/clients/limb_firmware/fil_fixture.h"

namespace cosafe::limb_fil_test {
namespace {

TEST_F(LimbFilTest, ACoilOnForFifteenSecondsIsForcedOff) {
  Start();
  LimbMessage cmd = Command(0, 0, 400, 0, 200);
  LimbMessage m{};
  LimbStatusMsg last_status{};
  const double t_end = MonotonicMs() + kLimbGuardMaxOnTimeMs + 1500.0;
  while (MonotonicMs() < t_end) {
    ASSERT_TRUE(SendMessage(fd_, &cmd, &seq_));
    const double t_slot = MonotonicMs() + 50;
    while (MonotonicMs() < t_slot && Next(&m, t_slot - MonotonicMs())) {
      if (m.type == LIMB_MSG_STATUS) last_status = m.body.status;
    }
  }
  EXPECT_TRUE(last_status.fault_flags & LIMB_DEV_FAULT_ON_TIME);
  EXPECT_FALSE(last_status.fault_flags & LIMB_DEV_FAULT_COMMAND_TIMEOUT);
  EXPECT_EQ(last_status.duty_permille[2], 0);

  // On the pins: one on-period of 15 s (to within a few ms), then off
  // while the commands went on.
  const std::vector<DutyRow> rows = ReadDutyLog(log_);
  double t_on = -1, t_off = -1;
  for (const DutyRow& r : rows) {
    if (t_on < 0 && r.permille[2] > 0) t_on = r.wall_ms;
    if (t_on >= 0 && t_off < 0 && r.permille[2] == 0) t_off = r.wall_ms;
  }
  ASSERT_GT(t_on, 0);
  ASSERT_GT(t_off, 0) << "the coil was never forced off";
  std::printf("continuous on-time on the pin: %.1f ms\n", t_off - t_on);
  EXPECT_NEAR(t_off - t_on, kLimbGuardMaxOnTimeMs, 50.0);
  ASSERT_FALSE(rows.empty());
  EXPECT_TRUE(rows.back().AllOff());  // still cooling down
}

}  // namespace
}  // namespace cosafe::limb_fil_test
