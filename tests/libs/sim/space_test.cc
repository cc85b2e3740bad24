#include "libs/sim/space.h"

#include <limits>
#include <vector>

#include "gmock/gmock.h"
#include "gtest/gtest.h"

namespace cosafe::sim {
namespace {

using ::testing::HasSubstr;

std::vector<double> V(const Eigen::VectorXd& v) { return {v.data(), v.data() + v.size()}; }

Eigen::VectorXd Vec(double a, double b) {
  Eigen::VectorXd v(2);
  v << a, b;
  return v;
}

Space Box2() { return Space::Box(Eigen::Vector2d(-1.0, -2.0), Eigen::Vector2d(1.0, 3.0)); }

TEST(SpaceTest, BoxAndDiscreteShapes) {
  const Space box = Box2();
  EXPECT_EQ(box.kind, Space::Kind::kBox);
  EXPECT_FALSE(box.is_discrete());
  EXPECT_EQ(box.dim(), 2);
  EXPECT_EQ(box.DebugString(), "Box(2)");
  const Space discrete = Space::Discrete(5);
  EXPECT_TRUE(discrete.is_discrete());
  EXPECT_EQ(discrete.dim(), 1);
  EXPECT_EQ(discrete.n, 5);
  EXPECT_EQ(discrete.DebugString(), "Discrete(5)");
}

TEST(SpaceTest, ValidateBoxAction) {
  const Space box = Box2();
  EXPECT_TRUE(ValidateAction(box, Eigen::Vector2d(0.5, -1.0)).ok());
  // Out of bounds is still valid: validation never clips.
  EXPECT_TRUE(ValidateAction(box, Eigen::Vector2d(10.0, -10.0)).ok());
  absl::Status s = ValidateAction(box, Eigen::Vector3d(0, 0, 0));
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("3 elements"));
  s = ValidateAction(box, Eigen::Vector2d(0.0, std::numeric_limits<double>::quiet_NaN()));
  EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument);
  EXPECT_THAT(s.message(), HasSubstr("action[1]"));
  s = ValidateAction(box, Eigen::Vector2d(-std::numeric_limits<double>::infinity(), 0.0));
  EXPECT_THAT(s.message(), HasSubstr("action[0]"));
}

TEST(SpaceTest, ValidateDiscreteAction) {
  const Space d = Space::Discrete(3);
  EXPECT_TRUE(ValidateAction(d, Eigen::VectorXd::Constant(1, 0.0)).ok());
  EXPECT_TRUE(ValidateAction(d, Eigen::VectorXd::Constant(1, 2.0)).ok());
  for (double bad : {-1.0, 3.0, 0.5, 1e300}) {
    const absl::Status s = ValidateAction(d, Eigen::VectorXd::Constant(1, bad));
    EXPECT_EQ(s.code(), absl::StatusCode::kInvalidArgument) << bad;
    EXPECT_THAT(s.message(), HasSubstr("[0, 3)")) << bad;
  }
  EXPECT_FALSE(ValidateAction(d, Eigen::Vector2d(0, 1)).ok());
  EXPECT_FALSE(ValidateAction(d, Eigen::VectorXd::Constant(1, std::nan(""))).ok());
}

TEST(SpaceTest, ClipToBox) {
  const Space box = Box2();
  Eigen::VectorXd a = Vec(0.5, -1.0);
  EXPECT_EQ(ClipToBox(box, a), 0.0);
  EXPECT_EQ(V(a), (std::vector<double>{0.5, -1.0}));
  a = Vec(1.5, -6.0);  // moves 0.5 and 4.0
  EXPECT_DOUBLE_EQ(ClipToBox(box, a), 4.0);
  EXPECT_EQ(V(a), (std::vector<double>{1.0, -2.0}));
  a = Vec(-1.25, 3.0);  // on the upper bound of element 1
  EXPECT_DOUBLE_EQ(ClipToBox(box, a), 0.25);
  EXPECT_EQ(V(a), (std::vector<double>{-1.0, 3.0}));
}

}  // namespace
}  // namespace cosafe::sim
