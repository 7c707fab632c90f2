#include "admission.h"

namespace graspd {

Admission::Admission(int max_unary, int max_streams, int max_batches)
    : max_unary_(max_unary), max_streams_(max_streams), max_batches_(max_batches) {}

int Admission::limit(Pool pool) const {
  switch (pool) {
    case Pool::kUnary:
      return max_unary_;
    case Pool::kStream:
      return max_streams_;
    case Pool::kBatch:
      return max_batches_;
  }
  return 0;
}

Admission::Ticket::~Ticket() {
  if (count_ == nullptr) return;
  count_->fetch_sub(1);
  total_->fetch_sub(1);
}

Admission::Ticket Admission::Admit(Pool pool) {
  if (draining_) return {};
  std::atomic<int>* count = pool == Pool::kUnary    ? &unary_
                            : pool == Pool::kStream ? &streams_
                                                    : &batches_;
  // Counted before the check so that concurrent callers never overshoot.
  if (count->fetch_add(1) >= limit(pool)) {
    count->fetch_sub(1);
    return {};
  }
  admitted_.fetch_add(1);
  return Ticket(count, &admitted_);
}

}  // namespace graspd
