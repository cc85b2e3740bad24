// A serial port (a USB CDC device such as the Arduino UNO's /dev/ttyACM0, or
// a pseudo-terminal of the limb emulators) in raw 8N1 mode, as an RAII
// object: the descriptor is closed by the destructor.
//
// Reads never block longer than the caller's timeout (poll), so the
// gateway's control loop can wait on the port and its wake-up event at once
// (fd()). A vanished device (USB unplugged, emulator pty closed) shows as
// Unavailable from Read or Write: the caller closes the port and reopens it
// by path later.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <span>
#include <string>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "absl/time/time.h"

namespace cosafe::services {

struct SerialPortOptions {
  std::string path;       // device or symlink, e.g. /dev/cosafe-limb0; required
  int baud = 115200;      // bit/s; one of 9600, 19200, 38400, 57600, 115200, 230400; default 115200
  bool exclusive = true;  // default true; TIOCEXCL: a second opener is refused
};

// InvalidArgument naming the field.
absl::Status ValidateSerialPortOptions(const SerialPortOptions& options);

class SerialPort {
 public:
  // Opens and configures the port (raw, 8N1, no flow control, non-blocking).
  // NotFound when the path does not exist, Unavailable when it cannot be
  // opened or configured (the message names the path and errno).
  static absl::StatusOr<std::unique_ptr<SerialPort>> Open(const SerialPortOptions& options);
  ~SerialPort();
  SerialPort(const SerialPort&) = delete;
  SerialPort& operator=(const SerialPort&) = delete;

  // Waits up to `timeout` for bytes and reads what is there (at most
  // buffer.size()). Returns the count (0 on timeout); Unavailable when the
  // device hung up or failed.
  absl::StatusOr<size_t> Read(std::span<uint8_t> buffer, absl::Duration timeout);
  // Writes every byte (waits up to `timeout` for room). Unavailable on a
  // hang-up or error, DeadlineExceeded when the device does not drain.
  absl::Status Write(std::span<const uint8_t> bytes, absl::Duration timeout);
  // Discards unread input and unsent output.
  void Flush();

  int fd() const { return fd_; }
  const std::string& path() const { return options_.path; }

 private:
  SerialPort(SerialPortOptions options, int fd) : options_(std::move(options)), fd_(fd) {}
  SerialPortOptions options_;
  int fd_ = -1;
};

}  // namespace cosafe::services
