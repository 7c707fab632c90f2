#include "stall_watchdog.h"

#include <algorithm>

namespace graspd {

StallWatchdog::StallWatchdog(Clock::duration bound) : bound_(bound), thread_([this] { Run(); }) {}

StallWatchdog::~StallWatchdog() {
  {
    std::lock_guard<std::mutex> lock(mutex_);
    stop_ = true;
  }
  stop_cv_.notify_all();
  thread_.join();
}

void StallWatchdog::Run() {
  // Looks a few times per bound: a stall is ended within 1.25 bounds.
  const Clock::duration period = std::clamp<Clock::duration>(
      bound_ / 4, std::chrono::milliseconds(10), std::chrono::milliseconds(500));
  std::unique_lock<std::mutex> lock(mutex_);
  while (!stop_cv_.wait_for(lock, period, [this] { return stop_; })) {
    const Clock::rep now = Clock::now().time_since_epoch().count();
    for (const auto& state : watched_) {
      const Clock::rep since = state->waiting_since.load();
      if (since != 0 && now - since > bound_.count() && !state->stalled.exchange(true)) {
        state->cancel();
      }
    }
  }
}

StallWatchdog::Watch::Watch(StallWatchdog* watchdog, std::function<void()> cancel)
    : watchdog_(watchdog), state_(std::make_shared<State>()) {
  state_->cancel = std::move(cancel);
  std::lock_guard<std::mutex> lock(watchdog_->mutex_);
  watchdog_->watched_.insert(state_);
}

StallWatchdog::Watch::~Watch() {
  std::lock_guard<std::mutex> lock(watchdog_->mutex_);
  watchdog_->watched_.erase(state_);
}

void StallWatchdog::Watch::WaitStarting() {
  state_->waiting_since = std::max<Clock::rep>(1, Clock::now().time_since_epoch().count());
}

void StallWatchdog::Watch::WaitDone() { state_->waiting_since = 0; }

bool StallWatchdog::Watch::stalled() const { return state_->stalled.load(); }

}  // namespace graspd
