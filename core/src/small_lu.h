// LU with partial pivoting of a small fixed-size matrix, P A = L U, written
// out with compile-time bounds: for the phase-I's 9 x 9 reduced system
// Eigen's PartialPivLU goes through its dynamic-size kernels (unblocked
// elimination and triangular solves over runtime strides), which at this size
// cost more than the arithmetic. The same algorithm (the largest pivot of
// each column, the first on ties; whole rows swapped), so the factors are
// those of PartialPivLU up to the order of rounding.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cmath>
#include <utility>

namespace grasp::internal {

template <int N>
class SmallLu {
 public:
  using Matrix = Eigen::Matrix<double, N, N>;
  using Vector = Eigen::Matrix<double, N, 1>;

  void Compute(const Matrix& a) {
    // The loops below are unrolled, so that every inner loop has a
    // compile-time trip count and vectorises (the same operations, element
    // by element).
    lu_ = a;
    for (int i = 0; i < N; ++i) row_[i] = i;
#pragma GCC unroll 16
    for (int k = 0; k < N; ++k) {
      int p = k;
      double biggest = std::abs(lu_(k, k));
      for (int i = k + 1; i < N; ++i) {
        if (std::abs(lu_(i, k)) > biggest) biggest = std::abs(lu_(i, k)), p = i;
      }
      if (p != k) {
        lu_.row(k).swap(lu_.row(p));
        std::swap(row_[k], row_[p]);
      }
      const double pivot = lu_(k, k);
      if (pivot == 0.0) continue;  // singular: the caller's pivot test sees it
      for (int i = k + 1; i < N; ++i) lu_(i, k) /= pivot;
      for (int j = k + 1; j < N; ++j) {
        const double ukj = lu_(k, j);
        for (int i = k + 1; i < N; ++i) lu_(i, j) -= lu_(i, k) * ukj;
      }
    }
  }

  // The factors: L strictly below the diagonal (unit diagonal), U on and above.
  const Matrix& matrixLU() const { return lu_; }

  Vector Solve(const Vector& b) const {
    Vector x;
    for (int i = 0; i < N; ++i) x[i] = b[row_[i]];
#pragma GCC unroll 16
    for (int i = 1; i < N; ++i) {
      double t = x[i];
      for (int j = 0; j < i; ++j) t -= lu_(i, j) * x[j];
      x[i] = t;
    }
#pragma GCC unroll 16
    for (int i = N - 1; i >= 0; --i) {
      double t = x[i];
      for (int j = i + 1; j < N; ++j) t -= lu_(i, j) * x[j];
      x[i] = t / lu_(i, i);
    }
    return x;
  }

 private:
  Matrix lu_ = Matrix::Zero();
  std::array<int, N> row_{};  // row i of P A is row row_[i] of A
};

}  // namespace grasp::internal
