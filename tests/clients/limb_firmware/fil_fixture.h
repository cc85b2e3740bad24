// Shared fixture of the limb firmware-in-the-loop tests: starts
// cosafe-limb-fil (compile definitions COSAFE_LIMB_FIL_BINARY and
// COSAFE_LIMB_FIRMWARE_ELF) with its pty link and --log-duties CSV in a
// fresh temporary directory, opens the pty in raw mode like the gateway
// opens /dev/ttyACM0, and sends and receives protocol messages.
#pragma once

#include <fcntl.h>
#include <poll.h>
#include <signal.h>
#include <sys/stat.h>
#include <sys/wait.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <string>
#include <vector>

#include "gtest/gtest.h"
#include "libs/limb_protocol/limb_guard.h"
#include "libs/limb_protocol/limb_protocol.h"

namespace cosafe::limb_fil_test {

inline double MonotonicMs() {
  timespec ts{};
  clock_gettime(CLOCK_MONOTONIC, &ts);
  return static_cast<double>(ts.tv_sec) * 1e3 + static_cast<double>(ts.tv_nsec) * 1e-6;
}

inline void SleepMs(double ms) { usleep(static_cast<useconds_t>(ms * 1e3)); }

inline int OpenRawSerial(const std::string& path) {
  const int fd = open(path.c_str(), O_RDWR | O_NOCTTY | O_NONBLOCK);
  if (fd < 0) return -1;
  termios tio{};
  tcgetattr(fd, &tio);
  cfmakeraw(&tio);
  cfsetispeed(&tio, B115200);
  cfsetospeed(&tio, B115200);
  tcsetattr(fd, TCSANOW, &tio);
  tcflush(fd, TCIOFLUSH);  // bytes the firmware sent before we connected
  return fd;
}

inline bool SendMessage(int fd, LimbMessage* msg, uint16_t* seq) {
  uint8_t frame[kLimbMaxFrame];
  msg->seq = (*seq)++;
  const size_t n = LimbEncode(msg, frame, sizeof frame);
  if (n == 0) return false;
  return write(fd, frame, n) == static_cast<ssize_t>(n);
}

inline LimbMessage Command(uint16_t up, uint16_t down, uint16_t left, uint16_t right, uint16_t timeout_ms) {
  LimbMessage m{};
  m.type = LIMB_MSG_COMMAND;
  m.body.command.duty_permille[0] = up;
  m.body.command.duty_permille[1] = down;
  m.body.command.duty_permille[2] = left;
  m.body.command.duty_permille[3] = right;
  m.body.command.timeout_ms = timeout_ms;
  return m;
}

struct DutyRow {
  double wall_ms = 0;
  std::array<int, 4> permille{};
  bool AllOff() const { return permille == std::array<int, 4>{0, 0, 0, 0}; }
};

inline std::vector<DutyRow> ReadDutyLog(const std::string& path) {
  std::vector<DutyRow> rows;
  std::ifstream in(path);
  std::string line;
  std::getline(in, line);  // header
  while (std::getline(in, line)) {
    DutyRow r;
    unsigned long long sim_ms = 0;
    if (std::sscanf(line.c_str(), "%lf,%llu,%d,%d,%d,%d", &r.wall_ms, &sim_ms, &r.permille[0], &r.permille[1],
                    &r.permille[2], &r.permille[3]) == 6) {
      rows.push_back(r);
    }
  }
  return rows;
}

// One cosafe-limb-fil process per test, with its pty link and duty log in a
// fresh temporary directory.
class LimbFilTest : public ::testing::Test {
 protected:
  void TearDown() override {
    if (fd_ >= 0) close(fd_);
    if (pid_ > 0) {
      kill(pid_, SIGTERM);
      int status = 0;
      for (int i = 0; i < 200 && waitpid(pid_, &status, WNOHANG) == 0; ++i) SleepMs(10);
      if (waitpid(pid_, &status, WNOHANG) == 0) {
        kill(pid_, SIGKILL);
        waitpid(pid_, &status, 0);
      }
    }
    if (!dir_.empty()) {
      std::string cmd = "rm -rf '" + dir_ + "'";
      if (std::system(cmd.c_str()) != 0) std::fprintf(stderr, "could not remove %s\n", dir_.c_str());
    }
  }

  // Starts the FIL and opens its pty; fails the test after 10 s.
  void Start(std::vector<std::string> extra = {}, std::string elf = COSAFE_LIMB_FIRMWARE_ELF) {
    char tmpl[] = "/tmp/cosafe_limb_fil_XXXXXX";
    ASSERT_NE(mkdtemp(tmpl), nullptr);
    dir_ = tmpl;
    link_ = dir_ + "/ttyACM0";
    log_ = dir_ + "/duties.csv";
    std::vector<std::string> args = {COSAFE_LIMB_FIL_BINARY, "--elf", elf, "--link", link_,
                                     "--log-duties",         log_};
    args.insert(args.end(), extra.begin(), extra.end());
    const std::string out = dir_ + "/fil.out";
    pid_ = fork();
    ASSERT_GE(pid_, 0);
    if (pid_ == 0) {
      const int o = open(out.c_str(), O_WRONLY | O_CREAT | O_TRUNC, 0644);
      if (o >= 0) {
        dup2(o, 1);
        dup2(o, 2);
      }
      std::vector<char*> argv;
      for (auto& a : args) argv.push_back(a.data());
      argv.push_back(nullptr);
      execv(argv[0], argv.data());
      _exit(127);
    }
    const double deadline = MonotonicMs() + 10000;
    struct stat st {};
    while (stat(link_.c_str(), &st) != 0 && MonotonicMs() < deadline) SleepMs(10);
    ASSERT_EQ(stat(link_.c_str(), &st), 0) << "no pty link from cosafe-limb-fil";
    fd_ = OpenRawSerial(link_);
    ASSERT_GE(fd_, 0);
    LimbDecoderInit(&decoder_);
    // The firmware is up once it talks (bytes sent before its UART is
    // initialised are lost, as on the real board).
    LimbMessage first{};
    ASSERT_TRUE(Next(&first, 5000)) << "no message from the firmware";
  }

  // Next valid message within `timeout_ms`, false on timeout.
  bool Next(LimbMessage* out, double timeout_ms) {
    const double deadline = MonotonicMs() + timeout_ms;
    for (;;) {
      while (pos_ < buf_.size()) {
        if (LimbDecoderPush(&decoder_, buf_[pos_++], out) == 1) return true;
      }
      buf_.clear();
      pos_ = 0;
      const double left = deadline - MonotonicMs();
      if (left <= 0) return false;
      pollfd p{fd_, POLLIN, 0};
      if (poll(&p, 1, static_cast<int>(std::ceil(left))) <= 0) continue;
      uint8_t tmp[256];
      const ssize_t n = read(fd_, tmp, sizeof tmp);
      if (n > 0) buf_.insert(buf_.end(), tmp, tmp + n);
    }
  }

  // Next message of `type` within `timeout_ms`.
  bool NextOfType(uint8_t type, LimbMessage* out, double timeout_ms) {
    const double deadline = MonotonicMs() + timeout_ms;
    while (MonotonicMs() < deadline) {
      if (!Next(out, deadline - MonotonicMs())) return false;
      if (out->type == type) return true;
    }
    return false;
  }

  // Sends `cmd` every 20 ms for `ms` milliseconds, reading (and dropping)
  // what arrives meanwhile; returns the wall time of the last send.
  double Stream(LimbMessage cmd, double ms) {
    const double t_end = MonotonicMs() + ms;
    double t_last = 0;
    LimbMessage m{};
    while (MonotonicMs() < t_end) {
      EXPECT_TRUE(SendMessage(fd_, &cmd, &seq_));
      t_last = MonotonicMs();
      const double t_slot = t_last + 20;
      while (MonotonicMs() < t_slot && Next(&m, t_slot - MonotonicMs())) {
      }
    }
    return t_last;
  }

  std::array<int, 4> LastDuties() {
    const std::vector<DutyRow> rows = ReadDutyLog(log_);
    return rows.empty() ? std::array<int, 4>{-1, -1, -1, -1} : rows.back().permille;
  }

  // Wall time of the first all-off duty row at or after `after_ms`, waiting
  // up to `wait_ms` for the log to show it; < 0 when it never does.
  double FirstAllOffAfter(double after_ms, double wait_ms) {
    const double deadline = MonotonicMs() + wait_ms;
    for (;;) {
      for (const DutyRow& r : ReadDutyLog(log_)) {
        if (r.wall_ms >= after_ms && r.AllOff()) return r.wall_ms;
      }
      if (MonotonicMs() > deadline) return -1;
      SleepMs(20);
    }
  }

  pid_t pid_ = -1;
  int fd_ = -1;
  std::string dir_, link_, log_;
  LimbDecoder decoder_{};
  std::vector<uint8_t> buf_;
  size_t pos_ = 0;
  uint16_t seq_ = 0;
};

}  // namespace cosafe::limb_fil_test
