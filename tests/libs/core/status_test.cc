#include "libs/core/status.h"

#include <string>

#include "gtest/gtest.h"

namespace cosafe::core {
namespace {

absl::StatusOr<int> ParsePositive(int x) {
  if (x <= 0) return absl::InvalidArgumentError("x must be > 0");
  return x;
}

absl::Status Doubled(int x, int* out) {
  COSAFE_ASSIGN_OR_RETURN(const int parsed, ParsePositive(x));
  *out = 2 * parsed;
  return absl::OkStatus();
}

absl::Status Chain(int x) {
  int out = 0;
  COSAFE_RETURN_IF_ERROR(Doubled(x, &out));
  return out == 2 * x ? absl::OkStatus() : absl::InternalError("wrong");
}

TEST(StatusTest, AssignOrReturnPropagatesValueAndError) {
  int out = 0;
  EXPECT_TRUE(Doubled(21, &out).ok());
  EXPECT_EQ(out, 42);
  out = -1;
  const absl::Status bad = Doubled(-3, &out);
  EXPECT_EQ(bad.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_EQ(out, -1) << "output must be untouched on error";
}

TEST(StatusTest, ReturnIfErrorStopsAtFirstError) {
  EXPECT_TRUE(Chain(5).ok());
  EXPECT_EQ(Chain(0).code(), absl::StatusCode::kInvalidArgument);
}

TEST(StatusTest, AnnotateKeepsCodeAndPrefixesMessage) {
  const absl::Status s = Annotate(absl::NotFoundError("no file"), "loading spec");
  EXPECT_EQ(s.code(), absl::StatusCode::kNotFound);
  EXPECT_EQ(s.message(), "loading spec: no file");
  EXPECT_TRUE(Annotate(absl::OkStatus(), "x").ok());
}

}  // namespace
}  // namespace cosafe::core
