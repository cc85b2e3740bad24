// Shared by the DDS Security tests (docs/DDS_SECURITY.md): credentials made
// by deploy/security/make-dds-security.sh in a temporary directory (removed
// at exit), and Peer, a dds_security_peer process (COSAFE_SECURITY_PEER)
// holding one more participant. Every user runs inside netns-run.
#pragma once

#include <sys/wait.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <functional>
#include <sstream>
#include <string>
#include <system_error>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/time/clock.h"
#include "absl/time/time.h"
#include "gtest/gtest.h"

namespace cosafe::transport::testing {

namespace fs = std::filesystem;

#define EXPECT_OK(expr)                                                  \
  do {                                                                   \
    auto status_or_ = (expr);                                            \
    EXPECT_TRUE(status_or_.ok()) << #expr << ": " << status_or_.status(); \
  } while (false)

inline std::string Script() {
  return absl::StrCat(COSAFE_SOURCE_DIR, "/deploy/security/make-dds-security.sh");
}

inline int RunScript(const std::string& args) {
  const std::string cmd = absl::StrCat("bash '", Script(), "' ", args, " >/dev/null 2>&1");
  const int rc = std::system(cmd.c_str());
  return WIFEXITED(rc) ? WEXITSTATUS(rc) : -1;
}

// The credentials every test shares: `main` (the deployment), `foreign` (the
// same roles under CAs of their own).
struct Credentials {
  std::string root;
  std::string main;
  std::string foreign;
};

inline const Credentials& Creds() {
  static const Credentials* creds = [] {
    auto* c = new Credentials;
    std::string tmpl = absl::StrCat(::testing::TempDir(), "cosafe-ddssec-XXXXXX");
    if (mkdtemp(tmpl.data()) == nullptr) {
      std::perror("mkdtemp");
      std::abort();
    }
    c->root = tmpl;
    std::atexit([] {
      std::error_code ec;
      std::filesystem::remove_all(Creds().root, ec);
    });
    c->main = absl::StrCat(c->root, "/main");
    c->foreign = absl::StrCat(c->root, "/foreign");
    for (const std::string& dir : {c->main, c->foreign}) {
      if (RunScript(absl::StrCat("'", dir, "'")) != 0) {
        std::fprintf(stderr, "make-dds-security.sh %s failed\n", dir.c_str());
        std::abort();
      }
    }
    return c;
  }();
  return *creds;
}


inline std::string ReadFile(const fs::path& path) {
  std::ifstream in(path);
  std::ostringstream text;
  text << in.rdbuf();
  return text.str();
}

inline bool WaitFor(const std::function<bool()>& pred, absl::Duration timeout) {
  const absl::Time deadline = absl::Now() + timeout;
  while (absl::Now() < deadline) {
    if (pred()) return true;
    absl::SleepFor(absl::Milliseconds(10));
  }
  return pred();
}


// One dds_security_peer process (see its file comment); its stdout is
// collected by Finish().
class Peer {
 public:
  // RUN_ID / DEVICE_ID: see dds_security_peer.cc (commands for a gateway).
  // `launcher` (optional) is put before the command, e.g. environment
  // settings and `nsenter --net=...` to run it in another namespace.
  Peer(const std::string& mode, int domain, const std::string& dir, const std::string& role,
       const std::string& source, int count, double seconds, const std::string& run_id = "",
       const std::string& device_id = "", const std::string& launcher = "") {
    std::string cmd = absl::StrCat(launcher, "'", COSAFE_SECURITY_PEER, "' ", mode, " ", domain, " '",
                                   dir.empty() ? "-" : dir, "' ", role, " ", source, " ", count,
                                   " ", seconds);
    if (!run_id.empty()) absl::StrAppend(&cmd, " ", run_id, " ", device_id);
    pipe_ = popen(cmd.c_str(), "r");
    if (pipe_ == nullptr) ADD_FAILURE() << "popen " << cmd;
  }
  ~Peer() { Finish(); }

  // Waits for the process to exit; its whole stdout.
  const std::string& Finish() {
    if (pipe_ != nullptr) {
      char buf[4096];
      size_t n = 0;
      while ((n = fread(buf, 1, sizeof(buf), pipe_)) > 0) out_.append(buf, n);
      exit_ = pclose(pipe_);
      pipe_ = nullptr;
    }
    return out_;
  }
  int exit_code() {
    Finish();
    return WIFEXITED(exit_) ? WEXITSTATUS(exit_) : -1;
  }
  // The number after "KEY " on its first line starting so (-1 if none).
  int Value(const std::string& key) {
    Finish();
    const std::string prefix = key + " ";
    size_t pos = 0;
    while (pos < out_.size()) {
      size_t eol = out_.find('\n', pos);
      if (eol == std::string::npos) eol = out_.size();
      const std::string line = out_.substr(pos, eol - pos);
      if (absl::StartsWith(line, prefix)) return std::atoi(line.c_str() + prefix.size());
      pos = eol + 1;
    }
    return -1;
  }
  int Matched() { return Value("matched"); }
  int Received(const std::string& source) { return std::max(0, Value("received " + source)); }
  bool Created() {
    Finish();
    return absl::StrContains(out_, "created\n");
  }

 private:
  FILE* pipe_ = nullptr;
  std::string out_;
  int exit_ = -1;
};

}  // namespace cosafe::transport::testing
