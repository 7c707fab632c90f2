// Admission: which calls graspd takes on. Unary calls, streams (gRPC's
// StreamIterations and SolveStream, and the live view) and batches
// (SolveBatch) have pools of their own, so that long streams or batch loops
// can never take the places Solve needs; past its pool's bound a call is
// refused at once (never queued), and once draining every new call is.
#pragma once

#include <array>
#include <atomic>

namespace graspd {

class Admission {
 public:
  enum class Pool { kUnary, kStream, kBatch };  // (indexes limits_ and counts_)

  Admission(int max_unary, int max_streams, int max_batches);

  // A place in a pool, held while alive; empty when the call was refused.
  class Ticket {
   public:
    Ticket() = default;
    Ticket(Ticket&& other) noexcept : count_(other.count_), total_(other.total_) {
      other.count_ = nullptr;
    }
    Ticket& operator=(Ticket&&) = delete;
    ~Ticket();
    explicit operator bool() const { return count_ != nullptr; }

   private:
    friend class Admission;
    Ticket(std::atomic<int>* count, std::atomic<int>* total) : count_(count), total_(total) {}
    std::atomic<int>* count_ = nullptr;
    std::atomic<int>* total_ = nullptr;
  };

  // A ticket, or an empty one when the pool is full or graspd is draining.
  Ticket Admit(Pool pool);
  int limit(Pool pool) const { return limits_[Index(pool)]; }

  // From now on every call is refused; admitted calls finish.
  void StartDraining() { draining_ = true; }
  bool draining() const { return draining_; }
  // Calls holding a ticket (refused calls never count).
  int admitted() const { return admitted_.load(); }
  // Calls holding a place in one pool.
  int admitted(Pool pool) const { return counts_[Index(pool)].load(); }

 private:
  static constexpr int kPools = 3;
  static int Index(Pool pool) { return static_cast<int>(pool); }
  const std::array<int, kPools> limits_;
  std::array<std::atomic<int>, kPools> counts_{};  // calls holding a place, per pool
  std::atomic<int> admitted_{0};
  std::atomic<bool> draining_{false};
};

}  // namespace graspd
