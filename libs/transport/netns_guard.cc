#include "libs/transport/netns_guard.h"

#include <arpa/inet.h>
#include <ifaddrs.h>
#include <linux/ethtool.h>
#include <linux/sockios.h>
#include <net/if.h>
#include <netinet/in.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cstdlib>
#include <cstring>

#include "absl/status/status.h"
#include "absl/strings/str_cat.h"

namespace cosafe::transport {
namespace {

constexpr uint32_t kMinVethNetmask = 0xffffff00u;  // /24

// The kernel driver of `interface` (ETHTOOL_GDRVINFO), "" when unknown.
std::string DriverOf(const std::string& interface) {
  const int fd = socket(AF_INET, SOCK_DGRAM | SOCK_CLOEXEC, 0);
  if (fd < 0) return "";
  ethtool_drvinfo info{};
  info.cmd = ETHTOOL_GDRVINFO;
  ifreq request{};
  std::strncpy(request.ifr_name, interface.c_str(), IFNAMSIZ - 1);
  request.ifr_data = reinterpret_cast<char*>(&info);
  const int rc = ioctl(fd, SIOCETHTOOL, &request);
  close(fd);
  if (rc != 0) return "";
  return std::string(info.driver, strnlen(info.driver, sizeof(info.driver)));
}

}  // namespace

absl::StatusOr<std::vector<VethSubnet>> IsolatedVethSubnets() {
  // pid 1's namespace is the host's where it can be read (it cannot in
  // some sandboxes; the interface check below is what keeps traffic off
  // real networks).
  struct stat self {};
  struct stat host {};
  if (stat("/proc/self/ns/net", &self) == 0 && stat("/proc/1/ns/net", &host) == 0 &&
      self.st_ino == host.st_ino && self.st_dev == host.st_dev) {
    return absl::FailedPreconditionError("the process runs in the host's network namespace");
  }
  // if_nameindex asks the kernel (netlink) about this namespace; sysfs
  // would show the namespace it was mounted in.
  struct if_nameindex* names = if_nameindex();
  if (names == nullptr) return absl::FailedPreconditionError("if_nameindex failed");
  std::string offender;
  for (const struct if_nameindex* n = names; n->if_index != 0 && n->if_name != nullptr; ++n) {
    const std::string name = n->if_name;
    if (name != "lo" && DriverOf(name) != "veth") {
      offender = name;
      break;
    }
  }
  if_freenameindex(names);
  if (!offender.empty()) {
    return absl::FailedPreconditionError(
        absl::StrCat("interface '", offender, "' of this network namespace is not a veth"));
  }
  ifaddrs* list = nullptr;
  if (getifaddrs(&list) != 0) return absl::FailedPreconditionError("getifaddrs failed");
  std::vector<VethSubnet> out;
  for (const ifaddrs* a = list; a != nullptr; a = a->ifa_next) {
    if (a->ifa_addr == nullptr || a->ifa_netmask == nullptr || a->ifa_addr->sa_family != AF_INET) {
      continue;
    }
    const std::string name = a->ifa_name;
    if (name == "lo") continue;
    VethSubnet s;
    s.interface = name;
    s.address = ntohl(reinterpret_cast<const sockaddr_in*>(a->ifa_addr)->sin_addr.s_addr);
    s.netmask = ntohl(reinterpret_cast<const sockaddr_in*>(a->ifa_netmask)->sin_addr.s_addr);
    out.push_back(s);
  }
  freeifaddrs(list);
  return out;
}

bool IsLoopbackOrIsolatedVethAddress(const std::string& ipv4) {
  in_addr a{};
  if (inet_pton(AF_INET, ipv4.c_str(), &a) != 1) return false;
  const uint32_t address = ntohl(a.s_addr);
  if ((address >> 24) == 127) return true;
  const char* opt_in = std::getenv(kAllowVethEnv);
  if (opt_in == nullptr || std::string(opt_in) != "1") return false;
  const absl::StatusOr<std::vector<VethSubnet>> subnets = IsolatedVethSubnets();
  if (!subnets.ok()) return false;
  for (const VethSubnet& s : *subnets) {
    if (s.netmask < kMinVethNetmask) continue;  // wider than /24
    const uint32_t host = address & ~s.netmask;
    if ((address & s.netmask) == (s.address & s.netmask) && host != 0 && host != ~s.netmask) {
      return true;
    }
  }
  return false;
}

}  // namespace cosafe::transport
