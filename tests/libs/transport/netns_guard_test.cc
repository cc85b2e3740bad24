// The network-rule guard of non-loopback DDS addresses (netns_guard.h):
// only loopback outside a veth subnet; inside a fresh namespace with a veth
// pair, addresses of the veth subnet are allowed and others are not; a
// non-veth device (a bridge) makes the namespace not isolated. The namespaces
// are made in forked children with unshare(CLONE_NEWNET) (root only).
#include "libs/transport/netns_guard.h"

#include <sched.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <functional>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace cosafe::transport {
namespace {

using ::testing::HasSubstr;

// Runs `body` in a forked child inside a new network namespace set up by
// `setup` (shell commands); returns the child's exit code (0 = body true).
int InFreshNamespace(const char* setup, const std::function<bool()>& body,
                     bool opt_in = true) {
  const pid_t pid = fork();
  if (pid == 0) {
    if (opt_in) setenv(kAllowVethEnv, "1", 1);
    if (unshare(CLONE_NEWNET) != 0) _exit(90);
    if (std::system(setup) != 0) _exit(91);
    _exit(body() ? 0 : 1);
  }
  int status = 0;
  waitpid(pid, &status, 0);
  return WIFEXITED(status) ? WEXITSTATUS(status) : -1;
}

constexpr char kVethSetup[] =
    "ip link set lo up && ip link add cosafe-a type veth peer name cosafe-b && "
    "ip addr add 10.77.0.1/30 dev cosafe-a && ip link set cosafe-a up && ip link set cosafe-b up";

TEST(NetnsGuardTest, OnlyLoopbackOutsideAVethSubnet) {
  EXPECT_TRUE(IsLoopbackOrIsolatedVethAddress("127.0.0.1"));
  EXPECT_TRUE(IsLoopbackOrIsolatedVethAddress("127.3.2.1"));
  EXPECT_FALSE(IsLoopbackOrIsolatedVethAddress("192.168.1.10"));
  EXPECT_FALSE(IsLoopbackOrIsolatedVethAddress("not-an-address"));
  EXPECT_FALSE(IsLoopbackOrIsolatedVethAddress(""));
}

TEST(NetnsGuardTest, VethSubnetOfAnIsolatedNamespaceIsAllowed) {
  if (geteuid() != 0) GTEST_SKIP() << "needs root for unshare(CLONE_NEWNET)";
  EXPECT_EQ(InFreshNamespace(kVethSetup,
                             [] {
                               const auto subnets = IsolatedVethSubnets();
                               return subnets.ok() && subnets->size() == 1 &&
                                      (*subnets)[0].interface == "cosafe-a" &&
                                      IsLoopbackOrIsolatedVethAddress("10.77.0.1") &&
                                      IsLoopbackOrIsolatedVethAddress("10.77.0.2") &&
                                      !IsLoopbackOrIsolatedVethAddress("10.77.0.0") &&
                                      !IsLoopbackOrIsolatedVethAddress("10.77.0.3") &&
                                      !IsLoopbackOrIsolatedVethAddress("10.77.0.5") &&
                                      !IsLoopbackOrIsolatedVethAddress("8.8.8.8");
                             }),
            0);
}

TEST(NetnsGuardTest, WithoutTheOptInOrOnAWideSubnetOnlyLoopback) {
  if (geteuid() != 0) GTEST_SKIP() << "needs root for unshare(CLONE_NEWNET)";
  EXPECT_EQ(InFreshNamespace(
                kVethSetup,
                [] {
                  return !IsLoopbackOrIsolatedVethAddress("10.77.0.1") &&
                         IsLoopbackOrIsolatedVethAddress("127.0.0.1");
                },
                /*opt_in=*/false),
            0);
  EXPECT_EQ(InFreshNamespace("ip link set lo up && ip link add cosafe-a type veth peer name "
                             "cosafe-b && ip addr add 10.0.0.1/8 dev cosafe-a",
                             [] {
                               return IsolatedVethSubnets().ok() &&
                                      !IsLoopbackOrIsolatedVethAddress("10.0.0.2") &&
                                      !IsLoopbackOrIsolatedVethAddress("10.200.1.1");
                             }),
            0);
}

TEST(NetnsGuardTest, ANonVethDeviceMakesTheNamespaceNotIsolated) {
  if (geteuid() != 0) GTEST_SKIP() << "needs root for unshare(CLONE_NEWNET)";
  const std::string setup = std::string(kVethSetup) +
                            " && ip link add cosafe-d type bridge && "
                            "ip addr add 10.88.0.1/24 dev cosafe-d";
  EXPECT_EQ(InFreshNamespace(setup.c_str(),
                             [] {
                               const auto subnets = IsolatedVethSubnets();
                               return !subnets.ok() &&
                                      std::string(subnets.status().message()).find("cosafe-d") !=
                                          std::string::npos &&
                                      !IsLoopbackOrIsolatedVethAddress("10.77.0.1") &&
                                      IsLoopbackOrIsolatedVethAddress("127.0.0.1");
                             }),
            0);
}

}  // namespace
}  // namespace cosafe::transport
