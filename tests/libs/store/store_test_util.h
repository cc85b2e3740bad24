// Test helpers for libs/store: a test-unique temporary directory removed
// when the test ends.
#pragma once

#include <stdlib.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <string>
#include <system_error>

#include "gtest/gtest.h"

namespace cosafe::store::testing {

class TempDir {
 public:
  TempDir() {
    const char* root = std::getenv("TEST_TMPDIR");
    const ::testing::TestInfo* info = ::testing::UnitTest::GetInstance()->current_test_info();
    std::string name = info != nullptr ? std::string(info->test_suite_name()) + "." + info->name()
                                       : std::string("store");
    for (char& c : name) {
      if (c == '/') c = '_';
    }
    std::string templ = std::string(root != nullptr ? root : "/tmp") + "/cosafe_store_" + name +
                        "_" + std::to_string(::getpid()) + "_XXXXXX";
    if (::mkdtemp(templ.data()) == nullptr) {
      ADD_FAILURE() << "mkdtemp(" << templ << ") failed";
    }
    path_ = templ;
  }
  ~TempDir() {
    std::error_code ec;
    // Restore write permission first so a read-only test leaves nothing.
    std::filesystem::permissions(path_, std::filesystem::perms::owner_all,
                                 std::filesystem::perm_options::add, ec);
    std::filesystem::remove_all(path_, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;

  const std::string& path() const { return path_; }
  std::string File(const std::string& name) const { return path_ + "/" + name; }

 private:
  std::string path_;
};

}  // namespace cosafe::store::testing
