// The host end of the limb's serial link for tests: opens a tty path raw and
// non-blocking (as the gateway opens /dev/ttyACM0), sends protocol messages
// and collects the frames the device sends, decoded by its own LimbDecoder.
#pragma once

#include <fcntl.h>
#include <poll.h>
#include <termios.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <functional>
#include <string>
#include <vector>

#include "clients/limb_emulator/unique_fd.h"
#include "libs/limb_protocol/limb_protocol.h"

namespace cosafe::limb::testing {

struct Received {
  LimbMessage message;
  std::chrono::steady_clock::time_point time;
};

class TestHost {
 public:
  using Clock = std::chrono::steady_clock;

  TestHost() { LimbDecoderInit(&decoder_); }

  // Opens `path` (a tty or a symlink to one) raw; false on failure.
  bool Open(const std::string& path) {
    fd_.reset(::open(path.c_str(), O_RDWR | O_NOCTTY | O_NONBLOCK));
    if (!fd_) return false;
    struct termios tio;
    if (::tcgetattr(fd_.get(), &tio) != 0) return false;
    ::cfmakeraw(&tio);
    if (::tcsetattr(fd_.get(), TCSANOW, &tio) != 0) return false;
    LimbDecoderInit(&decoder_);
    eof_ = false;
    return true;
  }
  void Close() { fd_.reset(); }
  int fd() const { return fd_.get(); }

  // Encodes and writes one message (seq assigned here); false on failure.
  bool Send(LimbMessage message) {
    message.seq = seq_++;
    uint8_t frame[kLimbMaxFrame];
    const size_t n = LimbEncode(&message, frame, sizeof frame);
    if (n == 0) return false;
    return ::write(fd_.get(), frame, n) == static_cast<ssize_t>(n);
  }
  bool SendHello(uint32_t nonce) {
    LimbMessage m{};
    m.type = LIMB_MSG_HELLO;
    m.body.hello.nonce = nonce;
    return Send(m);
  }
  bool SendCommand(uint16_t up, uint16_t down, uint16_t left, uint16_t right, uint16_t timeout_ms) {
    LimbMessage m{};
    m.type = LIMB_MSG_COMMAND;
    m.body.command.duty_permille[0] = up;
    m.body.command.duty_permille[1] = down;
    m.body.command.duty_permille[2] = left;
    m.body.command.duty_permille[3] = right;
    m.body.command.timeout_ms = timeout_ms;
    return Send(m);
  }
  bool SendHeartbeat(uint32_t host_ms) {
    LimbMessage m{};
    m.type = LIMB_MSG_HEARTBEAT;
    m.body.heartbeat.host_time_ms = host_ms;
    return Send(m);
  }

  // Reads whatever arrives for `duration` (at least one non-blocking pass),
  // appending decoded frames to received().
  void Pump(Clock::duration duration) {
    const Clock::time_point end = Clock::now() + duration;
    do {
      const auto left = std::chrono::duration_cast<std::chrono::milliseconds>(end - Clock::now());
      struct pollfd p = {fd_.get(), POLLIN, 0};
      ::poll(&p, 1, static_cast<int>(std::max<int64_t>(0, left.count())));
      if (p.revents & POLLHUP) hup_seen_ = true;
      ReadAvailable();
      if (eof_) return;
    } while (Clock::now() < end);
  }
  // Pumps until `done` holds or `timeout` passes; returns whether it held.
  bool PumpUntil(const std::function<bool()>& done, Clock::duration timeout) {
    const Clock::time_point end = Clock::now() + timeout;
    while (!done()) {
      if (Clock::now() >= end || eof_) return false;
      Pump(std::chrono::milliseconds(5));
    }
    return true;
  }

  // Index of the first received message of `type` at or after `from`, or -1.
  int Find(uint8_t type, size_t from = 0) const {
    for (size_t i = from; i < received_.size(); ++i) {
      if (received_[i].message.type == type) return static_cast<int>(i);
    }
    return -1;
  }
  int Count(uint8_t type, size_t from = 0) const {
    int n = 0;
    for (size_t i = from; i < received_.size(); ++i) n += received_[i].message.type == type;
    return n;
  }

  std::vector<Received>& received() { return received_; }
  const LimbDecoder& decoder() const { return decoder_; }
  bool eof() const { return eof_; }
  bool hup_seen() const { return hup_seen_; }
  int last_errno() const { return last_errno_; }

 private:
  void ReadAvailable() {
    uint8_t buf[512];
    for (;;) {
      const ssize_t n = ::read(fd_.get(), buf, sizeof buf);
      if (n == 0) {
        eof_ = true;
        return;
      }
      if (n < 0) {
        last_errno_ = errno;
        if (errno != EAGAIN && errno != EINTR) eof_ = true;
        return;
      }
      const Clock::time_point now = Clock::now();
      for (ssize_t i = 0; i < n; ++i) {
        LimbMessage m;
        if (LimbDecoderPush(&decoder_, buf[i], &m) == 1) received_.push_back({m, now});
      }
    }
  }

  UniqueFd fd_;
  LimbDecoder decoder_;
  uint16_t seq_ = 0;
  std::vector<Received> received_;
  bool eof_ = false;
  bool hup_seen_ = false;
  int last_errno_ = 0;
};

}  // namespace cosafe::limb::testing
