// The buffers of Newton's method (newton.cc): kept from one solve to the
// next by their owner, so that repeated solves of the same size allocate
// nothing (and glibc never trims and regrows its heap between them).
#pragma once

#include <Eigen/Cholesky>
#include <Eigen/Core>
#include <Eigen/QR>
#include <vector>

#include "block_kkt.h"
#include "friction_cone.h"

namespace grasp::internal {

struct NewtonWorkspace {
  Eigen::MatrixXd rows;  // G's balanced rows, the equality constraints
  std::vector<Eigen::Matrix4d> blocks;
  BlockKktSolver solver;
  bool damped = false;  // the last system needed damping
  double slope = 0.0;   // -g . d of the last step (g projected)
  // The null-space method's basis of {d : G d = 0}, built on first use by
  // each RunNewton (its rows change from solve to solve).
  Eigen::MatrixXd null_basis, reduced, hz;
  bool null_basis_ready = false;
  Eigen::HouseholderQR<Eigen::MatrixXd> qr;
  Eigen::MatrixXd full_q;
  Eigen::Matrix<double, 1, Eigen::Dynamic, Eigen::RowMajor> householder_row;
  Eigen::LDLT<Eigen::MatrixXd> ldlt;
  Eigen::VectorXd reduced_gradient, reduced_step;
  // Iterates, gradients and steps of one run.
  Eigen::VectorXd gradient, projected_gradient, trial, trial_gradient, path_start;
  BlockKktStep step, trial_step;
  ConeSet path_cones;  // the path following's cones with their log barrier
};

}  // namespace grasp::internal
