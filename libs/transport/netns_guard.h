// Which non-loopback addresses a DDS participant may use (the network rule,
// issue 9's partition tests).
//
// Every participant is loopback-only, except inside an ISOLATED network
// namespace: one whose interfaces are all lo or veth links (no physical or
// other virtual device) and that is not pid 1's (where that can be read).
// There a participant may also whitelist, and send to, the host addresses
// of the subnets of its veth interfaces: the project's own namespaces
// joined by veth pairs, as the partition tests build them under
// tools/netns-run. Three more conditions: the process opts in with
// COSAFE_DDS_ALLOW_VETH=1 in its environment (the partition tests set it
// for what they start), the subnet is /24 or narrower, and its network and
// broadcast addresses are never allowed. A profile naming any other address
// (a LAN profile on a developer machine or in CI) is still refused.
// Limitation: the far end of a veth is not checked (a container whose eth0
// is a veth on a host bridge looks isolated; the opt-in is what keeps such a
// process loopback-only).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/statusor.h"

namespace cosafe::transport {

// The opt-in: "1" allows the veth subnets (see above).
inline constexpr char kAllowVethEnv[] = "COSAFE_DDS_ALLOW_VETH";

struct VethSubnet {
  std::string interface;  // e.g. "cosafe-a"
  uint32_t address = 0;   // host byte order
  uint32_t netmask = 0;   // host byte order
};

// The veth subnets of this process's namespace when it is isolated (see
// above); FailedPrecondition saying why it is not (host namespace, an
// interface that is not a veth, ...).
absl::StatusOr<std::vector<VethSubnet>> IsolatedVethSubnets();

// True for 127.0.0.0/8, and (with the opt-in) for a host address inside
// one of the isolated namespace's veth subnets. `ipv4` is dotted-quad text;
// false otherwise.
bool IsLoopbackOrIsolatedVethAddress(const std::string& ipv4);

}  // namespace cosafe::transport
