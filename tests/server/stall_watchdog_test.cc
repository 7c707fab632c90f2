// The stall watchdog on its own: a write blocked past the bound is
// cancelled, once; short writes and finished streams never are.
#include "stall_watchdog.h"

#include <gtest/gtest.h>

#include <atomic>
#include <thread>

namespace graspd {
namespace {

using namespace std::chrono_literals;

// Waits (generously: the machine is shared) until pred holds.
bool Eventually(const std::function<bool()>& pred) {
  const auto until = std::chrono::steady_clock::now() + 10s;
  while (std::chrono::steady_clock::now() < until) {
    if (pred()) return true;
    std::this_thread::sleep_for(5ms);
  }
  return pred();
}

TEST(StallWatchdogTest, ABlockedWriteIsCancelledOnce) {
  StallWatchdog watchdog(50ms);
  std::atomic<int> cancels{0};
  StallWatchdog::Watch watch(&watchdog, [&cancels] { ++cancels; });
  watch.WaitStarting();
  ASSERT_TRUE(Eventually([&] { return cancels.load() > 0; }));
  EXPECT_TRUE(watch.stalled());
  std::this_thread::sleep_for(200ms);
  EXPECT_EQ(cancels.load(), 1);
}

TEST(StallWatchdogTest, WritesThatFinishAreNotCancelled) {
  StallWatchdog watchdog(std::chrono::seconds(5));
  std::atomic<int> cancels{0};
  StallWatchdog::Watch watch(&watchdog, [&cancels] { ++cancels; });
  for (int i = 0; i < 100; ++i) {
    watch.WaitStarting();
    std::this_thread::sleep_for(1ms);
    watch.WaitDone();
  }
  EXPECT_EQ(cancels.load(), 0);
  EXPECT_FALSE(watch.stalled());
}

TEST(StallWatchdogTest, AGoneStreamIsNeverCancelled) {
  StallWatchdog watchdog(20ms);
  std::atomic<int> cancels{0};
  {
    StallWatchdog::Watch watch(&watchdog, [&cancels] { ++cancels; });
    watch.WaitStarting();
  }
  std::this_thread::sleep_for(200ms);
  EXPECT_EQ(cancels.load(), 0);
}

}  // namespace
}  // namespace graspd
