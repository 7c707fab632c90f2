#include "solver_slots.h"

#include <chrono>

namespace graspd {

bool SolverSlots::Hold::Acquire(const std::function<bool()>& should_stop) {
  if (held_) return true;
  std::unique_lock<std::mutex> lock(slots_->mutex_);
  while (slots_->free_ == 0) {
    if (slots_->freed_.wait_for(lock, std::chrono::milliseconds(20)) == std::cv_status::timeout &&
        should_stop && should_stop()) {
      return false;
    }
  }
  --slots_->free_;
  held_ = true;
  return true;
}

bool SolverSlots::Hold::TryAcquire() {
  if (held_) return true;
  std::lock_guard<std::mutex> lock(slots_->mutex_);
  if (slots_->free_ == 0) return false;
  --slots_->free_;
  held_ = true;
  return true;
}

void SolverSlots::Hold::Release() {
  if (!held_) return;
  {
    std::lock_guard<std::mutex> lock(slots_->mutex_);
    ++slots_->free_;
  }
  held_ = false;
  slots_->freed_.notify_one();
}

}  // namespace graspd
