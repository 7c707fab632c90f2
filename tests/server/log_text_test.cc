// Client strings in log lines: escaped and truncated.
#include <gtest/gtest.h>

#include "logging.h"

namespace graspd {
namespace {

TEST(ForLogTest, PlainTextIsQuotedOnly) { EXPECT_EQ(ForLog("grasp-7"), "\"grasp-7\""); }

TEST(ForLogTest, NewlinesCannotForgeALine) {
  const std::string out = ForLog("x\n2026-01-01 error graspd: forged");
  EXPECT_EQ(out.find('\n'), std::string::npos);
  EXPECT_EQ(out, "\"x\\x0a2026-01-01 error graspd: forged\"");
}

TEST(ForLogTest, QuotesBackslashesAndNonAsciiAreEscaped) {
  EXPECT_EQ(ForLog("a\"b\\c"), "\"a\\\"b\\\\c\"");
  EXPECT_EQ(ForLog(std::string("\x1b[31m\xff\0", 7)), "\"\\x1b[31m\\xff\\x00\"");
}

TEST(ForLogTest, LongTextIsTruncatedAndItsSizeSaid) {
  const std::string out = ForLog(std::string(4 << 20, 'x'), 64);
  EXPECT_EQ(out, "\"" + std::string(64, 'x') + "\"... (4194304 bytes)");
  EXPECT_EQ(ForLog(std::string(64, 'y'), 64), "\"" + std::string(64, 'y') + "\"");
}

}  // namespace
}  // namespace graspd
