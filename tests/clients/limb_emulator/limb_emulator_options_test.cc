// LimbEmulatorOptions validation (errors name the field) and the port's
// life cycle without the real-time thread: the link points at the pty
// slave, is re-pointed on Replug and removed on Unplug and Stop.
#include <sys/stat.h>
#include <unistd.h>

#include <climits>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <string>

#include "clients/limb_emulator/limb_emulator.h"
#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace cosafe::limb {
namespace {

using ::testing::HasSubstr;

std::string TempDir() {
  char tmpl[] = "/tmp/limb_emulator_test_XXXXXX";
  const char* dir = ::mkdtemp(tmpl);
  return dir ? dir : "/tmp";
}

std::string ReadLink(const std::string& path) {
  char buf[PATH_MAX];
  const ssize_t n = ::readlink(path.c_str(), buf, sizeof buf - 1);
  if (n < 0) return "";
  return std::string(buf, static_cast<size_t>(n));
}

void ExpectInvalid(const LimbEmulatorOptions& options, const std::string& field) {
  const absl::Status status = ValidateLimbEmulatorOptions(options);
  EXPECT_EQ(status.code(), absl::StatusCode::kInvalidArgument) << field;
  EXPECT_THAT(std::string(status.message()), HasSubstr("LimbEmulatorOptions." + field));
  EXPECT_FALSE(LimbEmulator::Create(options).ok()) << field;
}

TEST(LimbEmulatorOptionsTest, DefaultsAreTheFirmwares) {
  const LimbEmulatorOptions o;
  EXPECT_TRUE(ValidateLimbEmulatorOptions(o).ok());
  EXPECT_EQ(o.sensor_period_ms, 20);
  EXPECT_EQ(o.status_period_ms, 100);
  EXPECT_EQ(o.guard.command_timeout_ms, 200);
  EXPECT_EQ(o.guard.max_duty_permille, 900);
  EXPECT_EQ(o.guard.max_on_time_ms, 15000u);
  EXPECT_EQ(o.guard.cool_down_ms, 5000u);
  EXPECT_EQ(o.firmware_version, (std::array<uint8_t, 3>{1, 0, 0}));
  EXPECT_TRUE(o.hardware_like);
}

TEST(LimbEmulatorOptionsTest, RejectsEachBadFieldByName) {
  LimbEmulatorOptions o;
  o.sensor_period_ms = 0;
  ExpectInvalid(o, "sensor_period_ms");
  o = {};
  o.status_period_ms = 30;
  ExpectInvalid(o, "status_period_ms");
  o = {};
  o.guard.command_timeout_ms = 0;
  ExpectInvalid(o, "guard.command_timeout_ms");
  o = {};
  o.guard.max_duty_permille = 1001;
  ExpectInvalid(o, "guard.max_duty_permille");
  o = {};
  o.guard.max_on_time_ms = 150;
  ExpectInvalid(o, "guard.max_on_time_ms");
  o = {};
  o.link_path = "/nonexistent_dir_for_limb_test/limb0";
  ExpectInvalid(o, "link_path");
  o = {};
  o.initial_state = {1.0, 2.0};
  ExpectInvalid(o, "initial_state");
  o = {};
  o.sensor_fault = 3;
  ExpectInvalid(o, "sensor_fault");
  o = {};
  o.rx_noise_probability = 1.5;
  ExpectInvalid(o, "rx_noise_probability");
  o = {};
  o.tx_noise_probability = -0.1;
  ExpectInvalid(o, "tx_noise_probability");
  o = {};
  o.tx_buffer_bytes = 8;
  ExpectInvalid(o, "tx_buffer_bytes");
  o = {};
  o.max_catch_up_ms = 5;
  ExpectInvalid(o, "max_catch_up_ms");
  o = {};
  o.physics.max_power_w = -1.0;
  const auto bad_physics = LimbEmulator::Create(o);
  ASSERT_FALSE(bad_physics.ok());
  EXPECT_THAT(std::string(bad_physics.status().message()), HasSubstr("LimbEmulatorOptions.physics"));
}

TEST(LimbEmulatorOptionsTest, RefusesToReplaceARegularFile) {
  const std::string dir = TempDir();
  const std::string path = dir + "/limb0";
  std::ofstream(path) << "not a link";
  LimbEmulatorOptions o;
  o.link_path = path;
  ExpectInvalid(o, "link_path");
  std::filesystem::remove_all(dir);
}

TEST(LimbEmulatorOptionsTest, LinkFollowsThePortThroughUnplugAndReplug) {
  const std::string dir = TempDir();
  const std::string link = dir + "/limb0";
  ASSERT_EQ(::symlink("/dev/null", link.c_str()), 0);  // a stale link is replaced
  LimbEmulatorOptions o;
  o.link_path = link;
  auto emulator = LimbEmulator::Create(o);
  ASSERT_TRUE(emulator.ok()) << emulator.status();
  const std::string first = (*emulator)->pty_path();
  EXPECT_THAT(first, HasSubstr("/dev/pts/"));
  EXPECT_EQ(ReadLink(link), first);

  ASSERT_TRUE((*emulator)->Unplug().ok());
  struct stat st;
  EXPECT_NE(::lstat(link.c_str(), &st), 0);
  EXPECT_EQ((*emulator)->pty_path(), "");
  EXPECT_FALSE((*emulator)->Unplug().ok());

  ASSERT_TRUE((*emulator)->Replug().ok());
  EXPECT_FALSE((*emulator)->Replug().ok());
  EXPECT_EQ(ReadLink(link), (*emulator)->pty_path());
  EXPECT_EQ((*emulator)->counters().power_ons, 2u);

  (*emulator)->Stop();
  EXPECT_NE(::lstat(link.c_str(), &st), 0);
  EXPECT_FALSE((*emulator)->Start().ok());
  std::filesystem::remove_all(dir);
}

TEST(LimbEmulatorOptionsTest, InitialStateIsTheLimbsState) {
  LimbEmulatorOptions o;
  o.initial_state = {10.0, -5.0, 0.0, 0.0, 30.0, 31.0, 32.0, 33.0};
  auto emulator = LimbEmulator::Create(o);
  ASSERT_TRUE(emulator.ok()) << emulator.status();
  const LimbEmulatorSnapshot s = (*emulator)->Snapshot();
  for (int i = 0; i < 8; ++i) EXPECT_DOUBLE_EQ(s.true_state[i], o.initial_state[i]) << i;
  EXPECT_NEAR(s.theta_norm_deg, std::hypot(10.0, 5.0), 1e-9);
  EXPECT_EQ(s.applied, (std::array<uint16_t, 4>{0, 0, 0, 0}));
  EXPECT_TRUE(s.plugged);
  EXPECT_FALSE(s.host_connected);
}

}  // namespace
}  // namespace cosafe::limb
