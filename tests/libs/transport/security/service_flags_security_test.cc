// The service binaries' --dds-security / --dds-security-role flags
// (services/common/service_main.h): a missing credential refuses to start
// naming the file, the default role is the binary's name without "cosafe-",
// inproc refuses the flag, and with complete credentials a binary serves and
// stops cleanly on SIGTERM. Runs inside ../shared/tools/netns-run.
#include <sys/wait.h>

#include <cstdio>
#include <string>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "gtest/gtest.h"
#include "tests/libs/transport/security/dds_security_test_support.h"

namespace cosafe::transport::testing {
namespace {

struct Launched {
  int exit_code = -1;
  std::string output;  // stdout and stderr
};

// Runs `args` (stopped with SIGTERM after `seconds`; exit status preserved).
Launched Launch(const std::string& args, int seconds) {
  const std::string cmd =
      absl::StrCat("timeout --preserve-status -s TERM ", seconds, " ", args, " 2>&1");
  Launched r;
  FILE* p = popen(cmd.c_str(), "r");
  if (p == nullptr) return r;
  char buf[4096];
  size_t n = 0;
  while ((n = fread(buf, 1, sizeof(buf), p)) > 0) r.output.append(buf, n);
  const int status = pclose(p);
  r.exit_code = WIFEXITED(status) ? WEXITSTATUS(status) : -1;
  return r;
}

std::string Without(const std::string& name, const std::string& file) {
  const fs::path dir = fs::path(Creds().root) / name;
  fs::remove_all(dir);
  fs::copy(Creds().main, dir, fs::copy_options::recursive);
  fs::remove_all(dir / file);
  return dir.string();
}

TEST(ServiceDdsSecurityFlags, MissingCredentialRefusesToStartNamingTheFile) {
  const std::string dir = Without("nokey", "safety-filter/key.pem");
  for (const char* transport : {"cyclonedds", "fastdds"}) {
    const Launched r = Launch(absl::StrCat(COSAFE_SAFETY_FILTER_BIN, " --transport ", transport,
                                      " --dds-security ", dir, " --run-id r1"),
                         10);
    EXPECT_EQ(r.exit_code, 1) << r.output;
    EXPECT_TRUE(absl::StrContains(r.output, dir + "/safety-filter/key.pem")) << r.output;
    EXPECT_FALSE(absl::StrContains(r.output, "serving")) << r.output;
  }
}

TEST(ServiceDdsSecurityFlags, DefaultRoleIsTheBinaryName) {
  const std::string dir = Without("nogateway", "limb-gateway");
  const Launched r = Launch(absl::StrCat(COSAFE_LIMB_GATEWAY_BIN,
                                    " --serial /dev/null --transport cyclonedds --dds-security ",
                                    dir),
                       10);
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_TRUE(absl::StrContains(r.output, "role 'limb-gateway'")) << r.output;

  // --dds-security-role picks another role's files (here: present).
  const Launched other = Launch(absl::StrCat(COSAFE_SAFETY_FILTER_BIN, " --transport cyclonedds",
                                        " --dds-security ", dir,
                                        " --dds-security-role limb-gateway --run-id r1"),
                           10);
  EXPECT_EQ(other.exit_code, 1) << other.output;
  EXPECT_TRUE(absl::StrContains(other.output, "role 'limb-gateway'")) << other.output;
}

TEST(ServiceDdsSecurityFlags, InprocRefusesTheFlag) {
  const Launched r = Launch(absl::StrCat(COSAFE_SAFETY_FILTER_BIN, " --transport inproc --dds-security ",
                                    Creds().main, " --run-id r1"),
                       10);
  EXPECT_EQ(r.exit_code, 1) << r.output;
  EXPECT_TRUE(absl::StrContains(r.output, "--dds-security")) << r.output;
}

TEST(ServiceDdsSecurityFlags, CompleteCredentialsServeAndStopOnSigterm) {
  for (const char* transport : {"cyclonedds", "fastdds"}) {
    const Launched r = Launch(absl::StrCat(COSAFE_SAFETY_FILTER_BIN, " --transport ", transport,
                                      " --dds-security ", Creds().main, " --run-id r1"),
                         3);
    EXPECT_EQ(r.exit_code, 0) << r.output;
    EXPECT_TRUE(absl::StrContains(r.output, "serving run 'r1'")) << r.output;
  }
}

}  // namespace
}  // namespace cosafe::transport::testing
