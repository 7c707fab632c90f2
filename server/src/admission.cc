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
  // A place is taken only while one is free (compare and swap), so that a
  // refused caller never counts, even for an instant: concurrent callers
  // never overshoot, a caller is never refused by another's refusal, and
  // the count is exact whenever it is read.
  int held = count->load();
  do {
    if (held >= limit(pool)) return {};
  } while (!count->compare_exchange_weak(held, held + 1));
  admitted_.fetch_add(1);
  return Ticket(count, &admitted_);
}

}  // namespace graspd
