// Sums of logarithms taken as one log of the product: barrier values sum
// a log per contact, and the logs were a tenth of a quality's time.
#pragma once

#include <cmath>
#include <cstdint>
#include <cstring>

namespace grasp::internal {

// std::frexp without the library call (a third of LogSum's time) for
// normal numbers, by the bits of the exponent; the same results.
inline double Frexp(double x, int* exponent) {
  std::uint64_t bits;
  std::memcpy(&bits, &x, sizeof bits);
  const int biased = static_cast<int>((bits >> 52) & 0x7ff);
  if (biased == 0 || biased == 0x7ff) return std::frexp(x, exponent);  // 0, subnormal, inf, NaN
  *exponent = biased - 1022;
  bits = (bits & ~(std::uint64_t{0x7ff} << 52)) | (std::uint64_t{1022} << 52);
  std::memcpy(&x, &bits, sizeof x);
  return x;
}

class LogSum {
 public:
  // term > 0 and finite (the caller checks).
  void Add(double term) {
    // Both factors in [0.5, 1) before they are multiplied: neither overflow
    // nor a subnormal term rounding to 0.
    int e_term = 0, e = 0;
    const double mantissa = Frexp(term, &e_term);
    product_ = Frexp(product_ * mantissa, &e);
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
