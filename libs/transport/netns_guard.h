// Which non-loopback addresses a DDS participant may use (the network rule,
// issue 9's partition tests).
//
// Every participant is loopback-only, except inside an ISOLATED network
// namespace: one whose interfaces are all lo or veth links (no physical or
// other virtual device) and that is not pid 1's (where that can be read). There a participant may also whitelist, and send
// to, the IPv4 addresses of the subnets of its veth interfaces: the
// project's own namespaces joined by veth pairs, as the partition tests
// build them under tools/netns-run. A profile naming any other address
// (a LAN profile on a developer machine or in CI) is still refused.
// Limitation: the far end of a veth is not checked (it could be in the
// host's namespace, if a test put it there).
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "absl/status/statusor.h"

namespace cosafe::transport {

struct VethSubnet {
  std::string interface;  // e.g. "cosafe-a"
  uint32_t address = 0;   // host byte order
  uint32_t netmask = 0;   // host byte order
};

// The veth subnets of this process's namespace when it is isolated (see
// above); FailedPrecondition saying why it is not (host namespace, an
// interface that is not a veth, ...).
absl::StatusOr<std::vector<VethSubnet>> IsolatedVethSubnets();

// True for 127.0.0.0/8, and for an address inside one of the isolated
// namespace's veth subnets. `ipv4` is dotted-quad text; false otherwise.
bool IsLoopbackOrIsolatedVethAddress(const std::string& ipv4);

}  // namespace cosafe::transport
