#include "admission.h"

namespace graspd {

Admission::Admission(int max_unary, int max_streams, int max_batches)
    : limits_{max_unary, max_streams, max_batches} {}

Admission::Ticket::~Ticket() {
  if (count_ == nullptr) return;
  count_->fetch_sub(1);
  total_->fetch_sub(1);
}

Admission::Ticket Admission::Admit(Pool pool) {
  if (draining_) return {};
  std::atomic<int>* count = &counts_[Index(pool)];
  // Counted before the check so that concurrent callers never overshoot.
  if (count->fetch_add(1) >= limit(pool)) {
    count->fetch_sub(1);
    return {};
  }
  admitted_.fetch_add(1);
  return Ticket(count, &admitted_);
}

}  // namespace graspd
