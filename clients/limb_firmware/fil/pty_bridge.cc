#include "clients/limb_firmware/fil/pty_bridge.h"

#include <fcntl.h>
#include <termios.h>
#include <unistd.h>

#include <cerrno>
#include <cstdlib>
#include <cstring>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"

namespace cosafe::limb_fil {

absl::StatusOr<std::unique_ptr<PtyBridge>> PtyBridge::Open(const std::string& link) {
  std::unique_ptr<PtyBridge> pty(new PtyBridge());
  pty->master_ = posix_openpt(O_RDWR | O_NOCTTY | O_NONBLOCK);
  if (pty->master_ < 0) return absl::InternalError(absl::StrCat("posix_openpt: ", std::strerror(errno)));
  if (grantpt(pty->master_) != 0 || unlockpt(pty->master_) != 0) {
    return absl::InternalError(absl::StrCat("grantpt/unlockpt: ", std::strerror(errno)));
  }
  const char* name = ptsname(pty->master_);
  if (name == nullptr) return absl::InternalError("ptsname failed");
  pty->slave_name_ = name;
  pty->slave_ = open(name, O_RDWR | O_NOCTTY | O_NONBLOCK);
  if (pty->slave_ < 0) {
    return absl::InternalError(absl::StrCat("open ", name, ": ", std::strerror(errno)));
  }
  termios tio{};
  if (tcgetattr(pty->slave_, &tio) == 0) {
    cfmakeraw(&tio);
    cfsetispeed(&tio, B115200);
    cfsetospeed(&tio, B115200);
    tcsetattr(pty->slave_, TCSANOW, &tio);
  }
  if (!link.empty()) {
    unlink(link.c_str());
    if (symlink(name, link.c_str()) != 0) {
      return absl::InvalidArgumentError(absl::StrCat("--link ", link, ": ", std::strerror(errno)));
    }
    pty->link_ = link;
  }
  return pty;
}

PtyBridge::~PtyBridge() {
  if (!link_.empty()) unlink(link_.c_str());
  if (slave_ >= 0) close(slave_);
  if (master_ >= 0) close(master_);
}

void PtyBridge::Read(std::vector<uint8_t>* out) {
  uint8_t buf[256];
  for (;;) {
    const ssize_t n = read(master_, buf, sizeof buf);
    if (n <= 0) return;
    out->insert(out->end(), buf, buf + n);
  }
}

size_t PtyBridge::Write(const uint8_t* data, size_t len) {
  size_t done = 0;
  while (done < len) {
    const ssize_t n = write(master_, data + done, len - done);
    if (n <= 0) break;
    done += static_cast<size_t>(n);
  }
  return len - done;
}

}  // namespace cosafe::limb_fil
