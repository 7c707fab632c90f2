// A deliberately naive, dense implementation of eq. (22): the full
// (N x N) matrix P, its dense inverse, and an explicit N^2 x N^2 projector
// (N = sum of the contacts' block sizes, 4k for soft fingers). It is the
// baseline of the benchmarks and an independent check of the O(k) flow.
#pragma once

#include <Eigen/Core>

#include "grasp/core/grasp_model.h"

namespace grasp::testing {

class DenseGradientFlow {
 public:
  enum class Projector {
    // I - A^+ A from the literal constraint matrix A = [A1; A2] of eq. (20)
    // (structure rows and equilibrium rows); only for small N.
    kFromConstraints,
    // Z Z^T from an orthonormal basis Z of the structured equilibrium
    // subspace; same matrix, cheaper to build.
    kFromBasis,
    // No projector: for the gradient and cost only (any N).
    kNone,
  };

  DenseGradientFlow(const GraspModel& model, double force_weight, double barrier_weight,
                    Projector projector);

  int dimension() const { return n_; }
  Eigen::MatrixXd PFromForces(const Eigen::VectorXd& f) const;
  Eigen::VectorXd ForcesFromP(const Eigen::MatrixXd& p) const;
  // One step of eq. (22) on P.
  void Step(Eigen::MatrixXd* p, double theta) const;
  // Gradient of psi in force space: B^T vec(W_p - P^-1 W_i P^-1).
  Eigen::VectorXd ForceGradient(const Eigen::VectorXd& f) const;
  // ||B^T vec(W_p)|| + ||B^T vec(P^-1 W_i P^-1)||: the size of the two terms
  // whose balance the gradient measures (its natural scale).
  double ForceGradientScale(const Eigen::VectorXd& f) const;
  double Cost(const Eigen::VectorXd& f) const;
  const Eigen::MatrixXd& projector() const { return projector_; }
  // Structure basis: column j is vec(E_j) for the j-th active force slot.
  const Eigen::MatrixXd& basis() const { return basis_; }

 private:
  const GraspModel& model_;
  int n_ = 0;
  double wp_, wi_;
  Eigen::MatrixXd basis_;      // N^2 x 4k (zero columns for inactive slots)
  Eigen::MatrixXd projector_;  // N^2 x N^2
};

}  // namespace grasp::testing
