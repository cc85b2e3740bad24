#include "libs/core/validate.h"

#include <limits>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace cosafe::core {
namespace {

using ::testing::HasSubstr;

TEST(ValidateTest, NamesTheField) {
  const absl::Status s = RequirePositive("radius", -1.0);
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("radius"));
  EXPECT_TRUE(RequirePositive("radius", 0.5).ok());
}

TEST(ValidateTest, RejectsNonFinite) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  EXPECT_FALSE(RequireFinite("dt", nan).ok());
  EXPECT_FALSE(RequireInRange("alpha", nan, 0, 1).ok());
  EXPECT_FALSE(RequireNonNegative("x", inf).ok());
  const std::vector<double> v = {1.0, 2.0, nan};
  const absl::Status s = RequireAllFinite("state", v);
  EXPECT_THAT(s.message(), HasSubstr("state[2]"));
}

TEST(ValidateTest, RangeAndOrder) {
  EXPECT_TRUE(RequireInRange("alpha", 1.0, 0, 1).ok());
  EXPECT_FALSE(RequireInRange("alpha", 1.5, 0, 1).ok());
  EXPECT_TRUE(RequireLess("d_min", 2, "d_max", 5).ok());
  EXPECT_THAT(RequireLess("d_min", 5, "d_max", 2).message(), HasSubstr("d_min"));
}

}  // namespace
}  // namespace cosafe::core
