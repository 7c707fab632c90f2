// The stall watchdog: ends streams that wait on their client too long. A
// write to a client that does not read blocks once its flow-control window
// is full, and a SolveStream's read blocks while its client sends nothing;
// one thread looks at the waits in progress and calls a stream's cancel
// function when one has lasted longer than the bound, so that the call
// ends and frees its thread.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <functional>
#include <memory>
#include <mutex>
#include <set>
#include <thread>

namespace graspd {

class StallWatchdog {
 public:
  using Clock = std::chrono::steady_clock;

  explicit StallWatchdog(Clock::duration bound);
  ~StallWatchdog();
  StallWatchdog(const StallWatchdog&) = delete;
  StallWatchdog& operator=(const StallWatchdog&) = delete;

  Clock::duration bound() const { return bound_; }

  // One stream, watched while alive. cancel runs on the watchdog's thread,
  // at most once, and never after the Watch is gone.
  class Watch {
   public:
    Watch(StallWatchdog* watchdog, std::function<void()> cancel);
    ~Watch();
    Watch(const Watch&) = delete;
    Watch& operator=(const Watch&) = delete;
    void WaitStarting();
    void WaitDone();
    // wait() (a write to the client or a read from it) timed as one wait.
    template <class Wait>
    bool Timed(Wait&& wait) {
      WaitStarting();
      const bool done = wait();
      WaitDone();
      return done;
    }
    // Whether the watchdog ended this stream.
    bool stalled() const;

   private:
    friend class StallWatchdog;
    struct State {
      std::function<void()> cancel;
      std::atomic<Clock::rep> waiting_since{0};  // 0: not waiting
      std::atomic<bool> stalled{false};
    };
    StallWatchdog* watchdog_;
    std::shared_ptr<State> state_;
  };

 private:
  void Run();

  const Clock::duration bound_;
  std::mutex mutex_;
  std::condition_variable stop_cv_;
  bool stop_ = false;
  std::set<std::shared_ptr<Watch::State>> watched_;
  std::thread thread_;
};

}  // namespace graspd
