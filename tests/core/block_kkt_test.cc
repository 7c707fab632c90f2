// The phase-I shape's block elimination (block_kkt.h) with its shortcuts
// (a unit column of the rows, the last global's coupling given as
// rho H e_n + eps e_n) against the same system solved without them.
#include "block_kkt.h"

#include <gtest/gtest.h>

#include <Eigen/Dense>
#include <random>
#include <vector>

#include "friction_cone.h"

namespace grasp::internal {
namespace {

TEST(BlockKkt, TheLastCouplingsShortcutGivesTheSameStep) {
  std::mt19937 rng(7);
  std::normal_distribution<double> normal;
  const auto random = [&](int rows, int cols) {
    Eigen::MatrixXd m(rows, cols);
    for (int i = 0; i < rows; ++i)
      for (int j = 0; j < cols; ++j) m(i, j) = normal(rng);
    return m;
  };
  for (int trial = 0; trial < 20; ++trial) {
    const int k = 3 + trial % 6;
    std::vector<Eigen::Matrix4d> blocks(k);
    std::vector<Eigen::Vector2d> hints(k);
    Eigen::MatrixXd coupling = Eigen::MatrixXd::Zero(4 * k, 2);
    Eigen::MatrixXd rows = random(7, 4 * k);
    for (int i = 0; i < k; ++i) {
      const Eigen::Matrix4d a = random(4, 4);
      blocks[i] = a * a.transpose() + 0.5 * Eigen::Matrix4d::Identity();
      hints[i] = Eigen::Vector2d(normal(rng), normal(rng));
      coupling.block<4, 1>(4 * i, 1) = hints[i][0] * blocks[i].col(kNormalSlot);
      coupling(4 * i + kNormalSlot, 1) += hints[i][1];
      if (i % 2 == 0) coupling(4 * i + kNormalSlot, 0) = normal(rng);  // some s couplings
      rows.block<1, 4>(6, 4 * i) << 0, 0, 1, 0;  // the normalisation row: unit columns
    }
    const Eigen::VectorXd gradient = random(4 * k, 1);
    Eigen::MatrixXd e = random(2, 2);
    e = e * e.transpose() + 10.0 * Eigen::Matrix2d::Identity();
    Eigen::VectorXd global_gradient = random(2, 1);
    Eigen::MatrixXd global_rows = random(7, 2);
    BlockKktProblem p;
    p.blocks = &blocks;
    p.gradient = &gradient;
    p.coupling = &coupling;
    p.global_hessian = &e;
    p.global_gradient = &global_gradient;
    p.rows = &rows;
    p.global_rows = &global_rows;
    BlockKktSolver plain, hinted;
    BlockKktStep a, b;
    ASSERT_TRUE(plain.Solve(p, &a));
    p.last_coupling = &hints;
    ASSERT_TRUE(hinted.Solve(p, &b));
    const double scale = a.dh.norm() + a.dg.norm();
    EXPECT_LE((a.dh - b.dh).norm(), 1e-10 * scale) << "trial " << trial;
    EXPECT_LE((a.dg - b.dg).norm(), 1e-10 * scale) << "trial " << trial;
    EXPECT_NEAR(a.decrement_squared, b.decrement_squared, 1e-10 * std::abs(a.decrement_squared));
  }
}

}  // namespace
}  // namespace grasp::internal
