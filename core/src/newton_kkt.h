// Newton's shape of the block KKT system (block_kkt.h): no globals and G's
// 6 rows, i.e. H dh + A^T nu = b1, A dh = b3, with H block diagonal (4x4 per
// contact). Written out for those sizes: the reduced system S = A H^-1 A^T
// is symmetric positive definite, so it is factorised as L D L^T (no
// square roots, one division per pivot).
#pragma once

#include <Eigen/Core>
#include <vector>

#include "block_kkt.h"
#include "small_ldlt.h"

namespace grasp::internal {

class NewtonKkt {
 public:
  using Vector6 = Eigen::Matrix<double, 6, 1>;
  using Matrix6 = Eigen::Matrix<double, 6, 6>;
  using Rows4 = Eigen::Matrix<double, 6, 4>;    // A's 4 columns of one contact
  using Columns = Eigen::Matrix<double, 4, 6>;  // their transpose

  // The step for b1 = -gradient, b3 = 0, with iterative refinement; false
  // when a block or the reduced system is (near) singular.
  bool Run(const BlockKktProblem& problem, BlockKktStep* step);

 private:
  bool Factor();
  // (dh, nu) for the right-hand side (b1, b3).
  void Solve(const Eigen::VectorXd& b1, const Vector6& b3, Eigen::VectorXd* dh, Vector6* nu);
  void Residual(const Eigen::VectorXd& b1, const Vector6& b3, const Eigen::VectorXd& dh,
                const Vector6& nu, Eigen::VectorXd* r1, Vector6* r3) const;
  double Curvature(const Eigen::VectorXd& dh) const;
  Eigen::Map<const Rows4> A(int i) const { return Eigen::Map<const Rows4>(rows_->data() + 24 * i); }

  const std::vector<Eigen::Matrix4d>* blocks_ = nullptr;
  const Eigen::MatrixXd* rows_ = nullptr;
  int k_ = 0;
  std::vector<Eigen::Matrix4d> inverse_;  // H_i^-1
  std::vector<Columns> at_;               // A_i^T
  std::vector<Columns> z_;                // H_i^-1 A_i^T
  std::vector<Eigen::Vector4d> y_;
  SmallLdlt<6> s_ldlt_;  // S = A H^-1 A^T
  Eigen::VectorXd b1_, dh_, r1_, ddh_;
};

}  // namespace grasp::internal
