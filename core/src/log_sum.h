// Sums of logarithms taken as one log of the product: barrier values sum
// a log per contact, and the logs were a tenth of a quality's time.
#pragma once

#include <cmath>

namespace grasp::internal {

class LogSum {
 public:
  // term > 0 and finite (the caller checks).
  void Add(double term) {
    int e = 0;
    product_ = std::frexp(product_ * term, &e);  // kept in [0.5, 1): no overflow
    exponent_ += e;
  }
  // log of the product of the terms added.
  double Value() const { return std::log(product_) + exponent_ * kLn2; }

 private:
  static constexpr double kLn2 = 0.69314718055994530942;
  double product_ = 1.0;
  int exponent_ = 0;
};

}  // namespace grasp::internal
