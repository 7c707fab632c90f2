// Admission: which calls graspd takes on. Unary calls, streams (gRPC's
// StreamIterations and SolveStream, and the live view) and batches
// (SolveBatch) have pools of their own, so that long streams or batch loops
// can never take the places Solve needs; past its pool's bound a call is
// refused at once (never queued), and once draining every new call is.
#pragma once

#include <atomic>

namespace graspd {

class Admission {
 public:
  enum class Pool { kUnary, kStream, kBatch };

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
  int limit(Pool pool) const;

  // From now on every call is refused; admitted calls finish.
  void StartDraining() { draining_ = true; }
  bool draining() const { return draining_; }
  // Calls holding a ticket (refused calls never count).
  int admitted() const { return admitted_.load(); }

 private:
  const int max_unary_;
  const int max_streams_;
  const int max_batches_;
  std::atomic<int> unary_{0};
  std::atomic<int> streams_{0};
  std::atomic<int> batches_{0};
  std::atomic<int> admitted_{0};
  std::atomic<bool> draining_{false};
};

}  // namespace graspd
