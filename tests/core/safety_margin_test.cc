#include <gtest/gtest.h>

#include <cmath>

#include "grasp/core/solver.h"

namespace grasp {
namespace {

TEST(SafetyMargin, SoftFingerFollowsEquationsThreeAndFour) {
  const Eigen::Vector4d f(0.3, -0.4, 2.0, 0.1);
  const double lambda = 2.0 - std::sqrt((0.09 + 0.16) / 0.5 + 0.01 / 0.3);
  EXPECT_DOUBLE_EQ(SafetyMargin(ContactModel::kSoftFinger, FrictionConvention::kPaper, 0.5, 0.3, f),
                   lambda / 2.0);
}

TEST(SafetyMargin, HardFingerIgnoresTorsion) {
  const Eigen::Vector4d f(0.3, -0.4, 2.0, 5.0);
  EXPECT_DOUBLE_EQ(SafetyMargin(ContactModel::kHardFinger, FrictionConvention::kPaper, 0.5, 0.3, f),
                   (2.0 - std::sqrt(0.25 / 0.5)) / 2.0);
}

TEST(SafetyMargin, FrictionlessIsOneWhenPushing) {
  EXPECT_DOUBLE_EQ(
      SafetyMargin(ContactModel::kFrictionless, FrictionConvention::kPaper, 0, 0, {0, 0, 3.0, 0}),
      1.0);
}

TEST(SafetyMargin, PullingIsNeverSafe) {
  EXPECT_LE(SafetyMargin(ContactModel::kSoftFinger, FrictionConvention::kPaper, 0.5, 0.3,
                         {0.1, 0, -1, 0}),
            -1.0);
  EXPECT_LT(
      SafetyMargin(ContactModel::kFrictionless, FrictionConvention::kPaper, 0, 0, {0, 0, -1, 0}),
      0.0);
  EXPECT_TRUE(std::isinf(
      SafetyMargin(ContactModel::kSoftFinger, FrictionConvention::kPaper, 0.5, 0.3, {1, 0, 0, 0})));
}

TEST(SafetyMargin, ZeroOnTheConeBoundary) {
  // (f1^2)/mu = f3^2 with mu = 0.5: f1 = sqrt(0.5) f3.
  const Eigen::Vector4d f(std::sqrt(0.5), 0, 1.0, 0);
  EXPECT_NEAR(SafetyMargin(ContactModel::kHardFinger, FrictionConvention::kPaper, 0.5, 0.3, f), 0.0,
              1e-15);
}

}  // namespace
}  // namespace grasp
