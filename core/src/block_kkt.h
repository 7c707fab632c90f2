// Newton steps for problems whose Hessian is block diagonal (4x4 per contact)
// plus a few global variables, under a few equality rows:
//
//   [ H    C   A_h^T ] [dh]   [-g_h]
//   [ C^T  E   A_g^T ] [dg] = [-g_g]
//   [ A_h  A_g   0   ] [nu]   [  0 ]
//
// Eliminating the blocks leaves a dense (m + r) system (m globals, r rows),
// so a step costs O(k): no (4k) x (4k) matrix is formed. Two shapes are
// supported: (m, r) = (0, 6) for Newton and (2, 7) for the phase-I problem.
#pragma once

#include <Eigen/Core>
#include <vector>

namespace grasp::internal {

struct BlockKktProblem {
  const std::vector<Eigen::Matrix4d>* blocks = nullptr;  // H, k blocks
  const Eigen::VectorXd* gradient = nullptr;             // g_h, 4k
  // Optional globals (m may be 0).
  const Eigen::MatrixXd* coupling = nullptr;  // C, 4k x m
  // Optional, per block: (rho, eps) with C's last column = rho H_i e_n +
  // eps e_n (n the normal slot), as where the last global enters a block's
  // barrier through its normal force only (the phase-I's u, the largest
  // margin's kappa): H_i^-1 of it is rho e_n + eps H_i^-1 e_n, no product.
  const std::vector<Eigen::Vector2d>* last_coupling = nullptr;
  const Eigen::MatrixXd* global_hessian = nullptr;   // E, m x m
  const Eigen::VectorXd* global_gradient = nullptr;  // g_g, m
  // Equality rows.
  const Eigen::MatrixXd* rows = nullptr;         // A_h, r x 4k
  const Eigen::MatrixXd* global_rows = nullptr;  // A_g, r x m (or nullptr)
};

struct BlockKktStep {
  Eigen::VectorXd dh;
  Eigen::VectorXd dg;
  // Newton decrement squared: -(g . step), equal to step^T H step.
  double decrement_squared = 0.0;
  // The rows' multipliers (the phase-I shape only): at a centred point,
  // A_h^T nu = -g_h and A_g^T nu = -g_g.
  Eigen::VectorXd nu;
};

// Solves the system above with iterative refinement (Newton's shape, see
// newton_kkt.h, only where its step is inconsistent). Keeps its
// workspace between calls, so a solver reused across iterations allocates
// nothing after the first.
class BlockKktSolver {
 public:
  BlockKktSolver();
  ~BlockKktSolver();
  BlockKktSolver(const BlockKktSolver&) = delete;
  BlockKktSolver& operator=(const BlockKktSolver&) = delete;

  // Returns false when a block or the reduced system is singular.
  // same_blocks: the problem differs from the last one solved only in the
  // globals' Hessian E (a damped retry), so the blocks' elimination is kept
  // and only the small reduced system is factorised again.
  bool Solve(const BlockKktProblem& problem, BlockKktStep* step, bool same_blocks = false);

 private:
  class Workspace;
  Workspace* workspace_;
};

}  // namespace grasp::internal
