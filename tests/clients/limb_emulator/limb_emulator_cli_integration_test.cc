// The cosafe-limb-emulator binary: it creates the link, answers on it,
// writes the --log-duties CSV, exits 0 on SIGTERM and after --duration-s,
// and removes the link on the way out.
#include <signal.h>
#include <spawn.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"
#include "tests/clients/limb_emulator/limb_test_host.h"

extern char** environ;

namespace cosafe::limb {
namespace {

using ::testing::HasSubstr;
using std::chrono::milliseconds;

class LimbEmulatorCliTest : public ::testing::Test {
 protected:
  void SetUp() override {
    char tmpl[] = "/tmp/limb_emulator_cli_XXXXXX";
    const char* dir = ::mkdtemp(tmpl);
    ASSERT_NE(dir, nullptr);
    dir_ = dir;
  }
  void TearDown() override {
    if (pid_ > 0) {
      ::kill(pid_, SIGKILL);
      ::waitpid(pid_, nullptr, 0);
    }
    std::filesystem::remove_all(dir_);
  }
  // Spawns the binary with `args`, stdout to dir_/stdout.
  void Spawn(const std::vector<std::string>& args) {
    posix_spawn_file_actions_t actions;
    posix_spawn_file_actions_init(&actions);
    const std::string out = dir_ + "/stdout";
    posix_spawn_file_actions_addopen(&actions, 1, out.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
    std::vector<std::string> all = {COSAFE_LIMB_EMULATOR_BINARY};
    all.insert(all.end(), args.begin(), args.end());
    std::vector<char*> argv;
    for (std::string& a : all) argv.push_back(a.data());
    argv.push_back(nullptr);
    ASSERT_EQ(posix_spawn(&pid_, argv[0], &actions, nullptr, argv.data(), environ), 0);
    posix_spawn_file_actions_destroy(&actions);
  }
  int Wait() {
    int status = 0;
    ::waitpid(pid_, &status, 0);
    pid_ = -1;
    return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  }
  std::string Stdout() const {
    std::ifstream in(dir_ + "/stdout");
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
  }

  std::string dir_;
  pid_t pid_ = -1;
};

TEST_F(LimbEmulatorCliTest, ServesTheLinkAndExitsZeroOnSigterm) {
  const std::string link = dir_ + "/limb0";
  const std::string csv = dir_ + "/duties.csv";
  Spawn({"--link", link, "--hardware-seed", "4", "--log-duties", csv, "--status-every-s", "0.2"});
  struct stat st;
  for (int i = 0; i < 200 && ::lstat(link.c_str(), &st) != 0; ++i) {
    std::this_thread::sleep_for(milliseconds(10));
  }
  testing::TestHost host;
  ASSERT_TRUE(host.Open(link));
  ASSERT_TRUE(host.SendHello(77));
  ASSERT_TRUE(host.PumpUntil([&] { return host.Find(LIMB_MSG_DEVICE_INFO) >= 0; }, milliseconds(2000)));
  EXPECT_EQ(host.received()[host.Find(LIMB_MSG_DEVICE_INFO)].message.body.device_info.nonce, 77u);
  ASSERT_TRUE(host.SendCommand(0, 0, 400, 0, 200));
  host.Pump(milliseconds(500));

  ASSERT_EQ(::kill(pid_, SIGTERM), 0);
  EXPECT_EQ(Wait(), 0);
  EXPECT_NE(::lstat(link.c_str(), &st), 0);
  const std::string out = Stdout();
  EXPECT_THAT(out, HasSubstr("pty /dev/pts/"));
  EXPECT_THAT(out, HasSubstr("link " + link));
  EXPECT_THAT(out, HasSubstr("host=yes"));

  std::ifstream in(csv);
  std::string line;
  ASSERT_TRUE(std::getline(in, line));
  EXPECT_EQ(line, "wall_ms,theta_x,theta_y,duty_up,duty_down,duty_left,duty_right");
  int rows = 0;
  bool left_on = false;
  while (std::getline(in, line)) {
    ++rows;
    left_on |= line.size() > 4 && line.substr(line.size() - 6) == ",400,0";
  }
  EXPECT_GT(rows, 20);
  EXPECT_TRUE(left_on);
}

TEST_F(LimbEmulatorCliTest, StopsAfterDuration) {
  const std::string link = dir_ + "/limb1";
  const auto start = std::chrono::steady_clock::now();
  Spawn({"--link", link, "--no-hardware-like", "--duration-s", "0.5"});
  EXPECT_EQ(Wait(), 0);
  EXPECT_LT(std::chrono::steady_clock::now() - start, std::chrono::seconds(5));
  EXPECT_THAT(Stdout(), HasSubstr("nominal"));
  struct stat st;
  EXPECT_NE(::lstat(link.c_str(), &st), 0);
}

TEST_F(LimbEmulatorCliTest, BadLinkDirectoryExitsTwo) {
  Spawn({"--link", "/nonexistent_dir_for_limb_test/limb0", "--duration-s", "0.1"});
  EXPECT_EQ(Wait(), 2);
}

}  // namespace
}  // namespace cosafe::limb
