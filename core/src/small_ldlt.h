// L D L^T of a small symmetric positive definite matrix, written out with
// compile-time bounds and no pivoting: the reduced systems of Newton's
// steps (6 x 6, S = A H^-1 A^T) and of the dual probes' barrier (6 x 6
// Hessians), where Eigen's pivoting LDLT cost more than the arithmetic.
// Positive definite in exact arithmetic is not always so to working
// precision: Compute refuses a pivot below 1e-14 of the largest (a test
// Eigen's LDLT does not make), and the probes then fall back to Eigen's.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>

namespace grasp::internal {

template <int N>
class SmallLdlt {
 public:
  using Matrix = Eigen::Matrix<double, N, N>;
  using Vector = Eigen::Matrix<double, N, 1>;

  // Factorises a (its lower triangle is read). False when a pivot is not
  // positive and finite, or is below 1e-14 of the largest: a (near)
  // singular or indefinite matrix.
  bool Compute(const Matrix& a) {
    double smallest = 0.0, largest = 0.0;
    // Not unrolled: with its loops unrolled (fewer instructions) Newton's
    // paper case ran 3-5 % slower.
    for (int j = 0; j < N; ++j) {
      double d = a(j, j);
      for (int q = 0; q < j; ++q) d -= l_(j, q) * ld_(j, q);
      if (!(d > 0.0) || !std::isfinite(d)) return false;
      smallest = j == 0 ? d : std::min(smallest, d);
      largest = std::max(largest, d);
      inv_d_[j] = 1.0 / d;
      for (int r = j + 1; r < N; ++r) {
        double v = a(r, j);
        for (int q = 0; q < j; ++q) v -= l_(r, q) * ld_(j, q);
        ld_(r, j) = v;  // L(r, j) d_j
        l_(r, j) = v * inv_d_[j];
      }
    }
    return smallest > 1e-14 * largest;
  }

  // a^-1 b, by L, D and L^T.
  Vector Solve(const Vector& b) const {
    Vector v;
    for (int j = 0; j < N; ++j) {
      double t = b[j];
      for (int q = 0; q < j; ++q) t -= l_(j, q) * v[q];
      v[j] = t;
    }
    Vector x;
    for (int j = N - 1; j >= 0; --j) {
      double t = v[j] * inv_d_[j];
      for (int q = j + 1; q < N; ++q) t -= l_(q, j) * x[q];
      x[j] = t;
    }
    return x;
  }

 private:
  // L unit lower (strictly below the diagonal), its entries times the
  // pivots, and 1 / D: no division on the pivots' dependency chain.
  Matrix l_ = Matrix::Zero(), ld_ = Matrix::Zero();
  Vector inv_d_ = Vector::Zero();
};

}  // namespace grasp::internal
