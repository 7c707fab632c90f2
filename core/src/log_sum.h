// Sums of logarithms taken as one log of the product: barrier values sum
// a log per contact, and the logs were a tenth of a quality's time.
#pragma once

#include <cmath>

namespace grasp::internal {

class LogSum {
 public:
  // term > 0 and finite (the caller checks).
  void Add(double term) {
    // Both factors in [0.5, 1) before they are multiplied: neither overflow
    // nor a subnormal term rounding to 0.
    int e_term = 0, e = 0;
    const double mantissa = std::frexp(term, &e_term);
    product_ = std::frexp(product_ * mantissa, &e);
    exponent_ += e + e_term;
  }
  // log of the product of the terms added.
  double Value() const { return std::log(product_) + exponent_ * kLn2; }

 private:
  static constexpr double kLn2 = 0.69314718055994530942;
  double product_ = 1.0;
  int exponent_ = 0;
};

}  // namespace grasp::internal
