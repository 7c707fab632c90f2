// SmallLu against a second method (Eigen's PartialPivLU) on random and
// badly scaled matrices: the same pivots, and solves that agree to rounding.
#include "small_lu.h"

#include <gtest/gtest.h>

#include <Eigen/LU>
#include <random>

namespace grasp::internal {
namespace {

using Matrix9 = Eigen::Matrix<double, 9, 9>;
using Vector9 = Eigen::Matrix<double, 9, 1>;

TEST(SmallLu, FactorsAndSolvesAsPartialPivLuDoes) {
  std::mt19937 rng(3);
  std::normal_distribution<double> normal;
  std::uniform_real_distribution<double> exponent(-6.0, 6.0);
  for (int trial = 0; trial < 500; ++trial) {
    Matrix9 a;
    for (int i = 0; i < 81; ++i) a.data()[i] = normal(rng);
    if (trial % 2 == 1) {
      // Rows and columns scaled over 1e+-6, as the phase-I's reduced system
      // is (the globals' curvature against the rows' part).
      Vector9 d;
      for (int i = 0; i < 9; ++i) d[i] = std::pow(10.0, exponent(rng));
      a = d.asDiagonal() * a * d.asDiagonal();
    }
    SmallLu<9> lu;
    lu.Compute(a);
    const Eigen::PartialPivLU<Matrix9> reference(a);
    EXPECT_LE((lu.matrixLU() - reference.matrixLU()).norm(),
              1e-12 * reference.matrixLU().norm())
        << "trial " << trial;
    Vector9 b;
    for (int i = 0; i < 9; ++i) b[i] = normal(rng);
    const Vector9 x = lu.Solve(b);
    const Vector9 y = reference.solve(b);
    EXPECT_LE((a * x - b).norm(), 1e-9 * (a.norm() * x.norm() + b.norm())) << "trial " << trial;
    EXPECT_LE((x - y).norm(), 1e-6 * y.norm()) << "trial " << trial;
  }
}

TEST(SmallLu, ASingularMatrixShowsAZeroPivot) {
  Matrix9 a = Matrix9::Identity();
  a.row(4).setZero();
  SmallLu<9> lu;
  lu.Compute(a);
  EXPECT_EQ(lu.matrixLU().diagonal().cwiseAbs().minCoeff(), 0.0);
}

}  // namespace
}  // namespace grasp::internal
