#include "services/limb_gateway/serial_port.h"

#include <fcntl.h>
#include <poll.h>
#include <sys/ioctl.h>
#include <termios.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

#include "absl/strings/str_cat.h"

namespace cosafe::services {
namespace {

speed_t SpeedOf(int baud) {
  switch (baud) {
    case 9600: return B9600;
    case 19200: return B19200;
    case 38400: return B38400;
    case 57600: return B57600;
    case 115200: return B115200;
    case 230400: return B230400;
    default: return B0;
  }
}

int PollMs(absl::Duration timeout) {
  if (timeout <= absl::ZeroDuration()) return 0;
  const int64_t ms = absl::ToInt64Milliseconds(absl::Ceil(timeout, absl::Milliseconds(1)));
  return ms > 60000 ? 60000 : static_cast<int>(ms);
}

absl::Status Errno(absl::string_view what, const std::string& path) {
  const int e = errno;
  return absl::UnavailableError(absl::StrCat(what, " ", path, ": ", std::strerror(e)));
}

}  // namespace

absl::Status ValidateSerialPortOptions(const SerialPortOptions& options) {
  if (options.path.empty()) return absl::InvalidArgumentError("SerialPortOptions.path is required");
  if (SpeedOf(options.baud) == B0) {
    return absl::InvalidArgumentError(
        absl::StrCat("SerialPortOptions.baud: ", options.baud,
                     " is not one of 9600, 19200, 38400, 57600, 115200, 230400"));
  }
  return absl::OkStatus();
}

absl::StatusOr<std::unique_ptr<SerialPort>> SerialPort::Open(const SerialPortOptions& options) {
  if (absl::Status s = ValidateSerialPortOptions(options); !s.ok()) return s;
  const int fd = ::open(options.path.c_str(), O_RDWR | O_NOCTTY | O_NONBLOCK | O_CLOEXEC);
  if (fd < 0) {
    if (errno == ENOENT) return absl::NotFoundError(absl::StrCat("serial port ", options.path, ": no such device"));
    return Errno("open", options.path);
  }
  std::unique_ptr<SerialPort> port(new SerialPort(options, fd));
  if (options.exclusive && ::ioctl(fd, TIOCEXCL) != 0) return Errno("TIOCEXCL", options.path);
  termios tio{};
  if (::tcgetattr(fd, &tio) != 0) return Errno("tcgetattr", options.path);
  ::cfmakeraw(&tio);
  tio.c_cflag |= CLOCAL | CREAD;
  tio.c_cflag &= ~static_cast<tcflag_t>(CSTOPB | CRTSCTS | PARENB);
  tio.c_cc[VMIN] = 0;
  tio.c_cc[VTIME] = 0;
  const speed_t speed = SpeedOf(options.baud);
  if (::cfsetispeed(&tio, speed) != 0 || ::cfsetospeed(&tio, speed) != 0) {
    return Errno("cfsetspeed", options.path);
  }
  if (::tcsetattr(fd, TCSANOW, &tio) != 0) return Errno("tcsetattr", options.path);
  ::tcflush(fd, TCIOFLUSH);
  return port;
}

SerialPort::~SerialPort() {
  if (fd_ >= 0) ::close(fd_);
}

absl::StatusOr<size_t> SerialPort::Read(std::span<uint8_t> buffer, absl::Duration timeout) {
  pollfd p{fd_, POLLIN, 0};
  const int r = ::poll(&p, 1, PollMs(timeout));
  if (r < 0) {
    if (errno == EINTR) return size_t{0};
    return Errno("poll", options_.path);
  }
  if (r == 0) return size_t{0};
  if ((p.revents & POLLIN) == 0 && (p.revents & (POLLHUP | POLLERR | POLLNVAL)) != 0) {
    return absl::UnavailableError(absl::StrCat("serial port ", options_.path, ": hung up"));
  }
  const ssize_t n = ::read(fd_, buffer.data(), buffer.size());
  if (n < 0) {
    if (errno == EAGAIN || errno == EINTR) return size_t{0};
    return Errno("read", options_.path);
  }
  if (n == 0 && (p.revents & POLLHUP) != 0) {
    return absl::UnavailableError(absl::StrCat("serial port ", options_.path, ": hung up"));
  }
  return static_cast<size_t>(n);
}

absl::Status SerialPort::Write(std::span<const uint8_t> bytes, absl::Duration timeout) {
  const absl::Time deadline = absl::Now() + timeout;
  size_t done = 0;
  while (done < bytes.size()) {
    const ssize_t n = ::write(fd_, bytes.data() + done, bytes.size() - done);
    if (n > 0) {
      done += static_cast<size_t>(n);
      continue;
    }
    if (n < 0 && errno != EAGAIN && errno != EINTR) return Errno("write", options_.path);
    const absl::Duration left = deadline - absl::Now();
    if (left <= absl::ZeroDuration()) {
      return absl::DeadlineExceededError(
          absl::StrCat("serial port ", options_.path, ": output did not drain"));
    }
    pollfd p{fd_, POLLOUT, 0};
    if (::poll(&p, 1, PollMs(left)) > 0 && (p.revents & (POLLHUP | POLLERR | POLLNVAL)) != 0) {
      return absl::UnavailableError(absl::StrCat("serial port ", options_.path, ": hung up"));
    }
  }
  return absl::OkStatus();
}

void SerialPort::Flush() { ::tcflush(fd_, TCIOFLUSH); }

}  // namespace cosafe::services
