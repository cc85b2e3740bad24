#include "services/limb_gateway/serial_port.h"

#include <fcntl.h>
#include <stdlib.h>
#include <unistd.h>

#include <array>
#include <string>

#include "gtest/gtest.h"

namespace cosafe::services {
namespace {

// A pty pair: the test holds the master, the SerialPort opens the slave.
struct Pty {
  int master = -1;
  std::string slave;
  Pty() {
    master = ::posix_openpt(O_RDWR | O_NOCTTY);
    if (master < 0 || ::grantpt(master) != 0 || ::unlockpt(master) != 0) return;
    std::array<char, 128> name{};
    if (::ptsname_r(master, name.data(), name.size()) == 0) slave = name.data();
  }
  ~Pty() { Close(); }
  void Close() {
    if (master >= 0) ::close(master);
    master = -1;
  }
};

TEST(SerialPort, ReadsAndWritesRawBytesIncludingZeroAndControlCharacters) {
  Pty pty;
  ASSERT_FALSE(pty.slave.empty());
  absl::StatusOr<std::unique_ptr<SerialPort>> port = SerialPort::Open({pty.slave, 115200, true});
  ASSERT_TRUE(port.ok()) << port.status();
  const std::array<uint8_t, 6> out = {0x00, 0x0a, 0x0d, 0x03, 0x11, 0xff};  // NUL, LF, CR, ^C, XON, 0xff
  ASSERT_EQ(::write(pty.master, out.data(), out.size()), 6);
  std::array<uint8_t, 16> in{};
  size_t got = 0;
  for (int i = 0; i < 20 && got < out.size(); ++i) {
    absl::StatusOr<size_t> n = (*port)->Read(std::span<uint8_t>(in.data() + got, in.size() - got),
                                             absl::Milliseconds(50));
    ASSERT_TRUE(n.ok()) << n.status();
    got += *n;
  }
  ASSERT_EQ(got, out.size());
  EXPECT_TRUE(std::equal(out.begin(), out.end(), in.begin()));
  ASSERT_TRUE((*port)->Write(out, absl::Milliseconds(100)).ok());
  std::array<uint8_t, 16> back{};
  ssize_t n = 0;
  for (int i = 0; i < 50 && n <= 0; ++i) {
    n = ::read(pty.master, back.data(), back.size());
    if (n <= 0) ::usleep(2000);
  }
  ASSERT_EQ(n, 6);
  EXPECT_TRUE(std::equal(out.begin(), out.end(), back.begin()));
}

TEST(SerialPort, TimesOutWithoutDataAndReportsAHangUpAsUnavailable) {
  Pty pty;
  absl::StatusOr<std::unique_ptr<SerialPort>> port = SerialPort::Open({pty.slave, 115200, true});
  ASSERT_TRUE(port.ok()) << port.status();
  std::array<uint8_t, 8> in{};
  absl::StatusOr<size_t> n = (*port)->Read(in, absl::Milliseconds(20));
  ASSERT_TRUE(n.ok());
  EXPECT_EQ(*n, 0u);
  pty.Close();  // the device vanished (USB unplugged)
  n = (*port)->Read(in, absl::Milliseconds(50));
  EXPECT_EQ(n.status().code(), absl::StatusCode::kUnavailable) << n.status();
}

TEST(SerialPort, MissingDeviceIsNotFoundAndBadOptionsNameTheField) {
  EXPECT_EQ(SerialPort::Open({"/nonexistent/cosafe-limb", 115200, true}).status().code(),
            absl::StatusCode::kNotFound);
  const absl::Status bad = SerialPort::Open({"/dev/null", 12345, true}).status();
  EXPECT_EQ(bad.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_NE(bad.message().find("baud"), std::string::npos);
  EXPECT_NE(SerialPort::Open({"", 115200, true}).status().message().find("path"), std::string::npos);
}

}  // namespace
}  // namespace cosafe::services
