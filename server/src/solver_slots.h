// Solver slots: at most `workers` solves compute at once (one per core).
// A streaming call holds its slot only while computing: it gives it back
// before each write and takes one again after, so that a client that stops
// reading stalls its own call only, never another caller's solve.
#pragma once

#include <condition_variable>
#include <functional>
#include <mutex>

namespace graspd {

class SolverSlots {
 public:
  explicit SolverSlots(int slots) : free_(slots) {}

  // One call's claim on a slot; released when it goes out of scope.
  class Hold {
   public:
    explicit Hold(SolverSlots* slots) : slots_(slots) {}
    Hold(const Hold&) = delete;
    Hold& operator=(const Hold&) = delete;
    ~Hold() { Release(); }
    // Waits for a free slot; false, without a slot, once should_stop()
    // (asked every 20 ms while waiting) says so.
    bool Acquire(const std::function<bool()>& should_stop);
    // A free slot now, or false at once (for a thread that must not wait).
    bool TryAcquire();
    void Release();

   private:
    SolverSlots* slots_;
    bool held_ = false;
  };

 private:
  std::mutex mutex_;
  std::condition_variable freed_;
  int free_;
};

}  // namespace graspd
