// Who may drive the live view: origins, and tokens over plain HTTP.
#include "live_view_policy.h"

#include <gtest/gtest.h>

namespace graspd {
namespace {

TEST(LiveViewPolicyTest, SameOriginAndNoOriginAreAllowed) {
  const LiveViewPolicy policy("", false);
  EXPECT_TRUE(policy.OriginAllowed("", "127.0.0.1:9464"));
  EXPECT_TRUE(policy.OriginAllowed("http://127.0.0.1:9464", "127.0.0.1:9464"));
  EXPECT_FALSE(policy.OriginAllowed("http://evil.example", "127.0.0.1:9464"));
  EXPECT_FALSE(policy.OriginAllowed("https://127.0.0.1:9464", "127.0.0.1:9464"));
  EXPECT_FALSE(policy.OriginAllowed("http://127.0.0.1:9464", ""));
  EXPECT_FALSE(policy.Configured("http://127.0.0.1:9464"));
}

TEST(LiveViewPolicyTest, ConfiguredOriginsAreAllowed) {
  const LiveViewPolicy policy(" https://ops.example/ ,http://localhost:3000", false);
  EXPECT_TRUE(policy.OriginAllowed("https://ops.example", "graspd:9464"));
  EXPECT_TRUE(policy.OriginAllowed("http://localhost:3000", "graspd:9464"));
  EXPECT_TRUE(policy.Configured("https://ops.example"));
  EXPECT_FALSE(policy.OriginAllowed("https://ops.example.evil", "graspd:9464"));
  EXPECT_FALSE(policy.Configured(""));
}

TEST(LiveViewPolicyTest, WithTlsATokenIsTakenFromLoopbackOnly) {
  const LiveViewPolicy tls("", true);
  EXPECT_TRUE(tls.TokenAllowedFrom("127.0.0.1"));
  EXPECT_TRUE(tls.TokenAllowedFrom("127.3.2.1"));
  EXPECT_TRUE(tls.TokenAllowedFrom("::1"));
  EXPECT_TRUE(tls.TokenAllowedFrom("::ffff:127.0.0.1"));
  EXPECT_FALSE(tls.TokenAllowedFrom("10.1.2.3"));
  EXPECT_FALSE(tls.TokenAllowedFrom("192.168.1.127"));
  EXPECT_FALSE(tls.TokenAllowedFrom("::ffff:10.0.0.1"));
  EXPECT_FALSE(tls.TokenAllowedFrom("fe80::1"));
  const LiveViewPolicy plain("", false);
  EXPECT_TRUE(plain.TokenAllowedFrom("10.1.2.3"));
}

}  // namespace
}  // namespace graspd
