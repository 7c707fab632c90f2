// The bearer token check.
#include "bearer_auth.h"

#include <gtest/gtest.h>

namespace graspd {
namespace {

TEST(BearerAuthTest, AcceptsExactlyTheToken) {
  const BearerAuth auth("s3cret");
  EXPECT_TRUE(auth.enabled());
  EXPECT_TRUE(auth.Allows("Bearer s3cret"));
  for (const char* wrong : {"", "Bearer", "Bearer ", "Bearer s3cre", "Bearer s3cret ",
                            "bearer s3cret", "Bearer S3cret", "Bearer s3cretx"}) {
    EXPECT_FALSE(auth.Allows(wrong)) << wrong;
  }
}

TEST(BearerAuthTest, NoTokenAllowsEveryCall) {
  const BearerAuth auth("");
  EXPECT_FALSE(auth.enabled());
  EXPECT_TRUE(auth.Allows(""));
  EXPECT_TRUE(auth.Allows("Bearer anything"));
}

TEST(ConstantTimeEqualsTest, IsEquality) {
  EXPECT_TRUE(ConstantTimeEquals("", ""));
  EXPECT_TRUE(ConstantTimeEquals("abc", "abc"));
  EXPECT_FALSE(ConstantTimeEquals("abc", "abd"));
  EXPECT_FALSE(ConstantTimeEquals("abc", "ab"));
  EXPECT_FALSE(ConstantTimeEquals("abc", ""));
  EXPECT_FALSE(ConstantTimeEquals("", "abc"));
  // A prefix repeated must not pass for the whole.
  EXPECT_FALSE(ConstantTimeEquals("abab", "ab"));
}

}  // namespace
}  // namespace graspd
