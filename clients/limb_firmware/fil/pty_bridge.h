// A pseudo-terminal standing in for the Arduino UNO's USB serial port: the
// firmware-in-the-loop host keeps the master side, a client (the limb
// gateway, a test) opens the slave like /dev/ttyACM0, optionally through a
// symlink. The host holds the slave open itself, in raw mode, so the master
// never sees a hang-up while no client is connected and bytes the firmware
// sends then are simply buffered (up to the kernel's pty buffer, then
// dropped, like a UART nobody listens to).
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/statusor.h"

namespace cosafe::limb_fil {

class PtyBridge {
 public:
  // Opens a pty; with a non-empty `link`, replaces `link` by a symlink to
  // the slave (removed again by the destructor).
  static absl::StatusOr<std::unique_ptr<PtyBridge>> Open(const std::string& link);
  ~PtyBridge();
  PtyBridge(const PtyBridge&) = delete;
  PtyBridge& operator=(const PtyBridge&) = delete;

  const std::string& slave_name() const { return slave_name_; }
  // Appends every byte the client wrote so far (non-blocking).
  void Read(std::vector<uint8_t>* out);
  // Writes what the kernel takes now; returns bytes dropped (buffer full).
  size_t Write(const uint8_t* data, size_t len);

 private:
  PtyBridge() = default;
  int master_ = -1;
  int slave_ = -1;
  std::string slave_name_;
  std::string link_;
};

}  // namespace cosafe::limb_fil
