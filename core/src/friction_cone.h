// The friction matrices P_i of eq. (2) and the cost psi of eq. (21), worked
// block by block so that nothing of size (4k)^2 is ever formed.
//
// Each contact's P_i is held as a 4x4 matrix in eq. (2)'s row order
// [t-row, tau-row, torsion-row, last]; rows a model lacks are padded with a
// constant 1 and weight 0, so they add nothing to psi or its derivatives.
// A normal-force limit adds a 1x1 block (f_max - f3) to P, weighted by the
// barrier weight of the last row: the limit is kept like a cone.
#pragma once

#include <Eigen/Core>
#include <array>
#include <vector>

#include "grasp/core/grasp_model.h"
#include "grasp/core/solver_options.h"

namespace grasp::internal {

// Slot of a flat force vector: [t, tau, n, torsion] = 0, 1, 2, 3.
constexpr int kNormalSlot = 2;
// P_i row holding the off-diagonal entry of each tangential slot.
constexpr std::array<int, 4> kRowOfSlot = {0, 1, -1, 2};
constexpr int kLastRow = 3;

using Matrix4 = Eigen::Matrix4d;
using Vector4 = Eigen::Vector4d;

// Per-contact cone data for one tightening factor sigma = 1 / (1 - rho_min).
struct ConeBlock {
  std::array<bool, 4> active{};
  std::array<bool, 4> real_row{};   // rows of P_i the model has
  Vector4 scale = Vector4::Zero();  // off-diagonal factor per slot (alpha*sigma...)
  double max_normal = 0.0;
  Vector4 force_weight = Vector4::Zero();    // diag W_p (0 on padded rows)
  Vector4 barrier_weight = Vector4::Zero();  // diag W_i (0 on padded rows)
  double linear = 0.0;                       // tr(W_p P_i) = linear * f3
};

class ConeSet {
 public:
  ConeSet() = default;
  ConeSet(const GraspModel& model, const SolverOptions& options, double sigma);
  // The same as constructing anew, keeping the blocks' storage (a solver's
  // workspace reuses one set from solve to solve).
  void Reset(const GraspModel& model, const SolverOptions& options, double sigma);

  int contact_count() const { return static_cast<int>(blocks_.size()); }
  const ConeBlock& block(int i) const { return blocks_[i]; }
  double sigma() const { return sigma_; }

  // The (tightened) eigenvalue f3 - sigma * sqrt(alpha^2 (f1^2 + f2^2) +
  // beta^2 f4^2) of contact i; positive strictly inside the cone.
  double Eigenvalue(int i, const double* f) const;
  // Inside every tightened cone and below every normal-force limit.
  bool StrictlyInside(const Eigen::VectorXd& x) const;

  Matrix4 BuildP(int i, const double* f) const;
  // P_i^-1 in closed form (P_i is an arrow matrix): accurate up to the cone's
  // boundary, where a general 4x4 inverse loses digits.
  Matrix4 InverseP(int i, const double* f) const;

  // psi(x) = sum tr(W_p P_i + W_i P_i^-1) (+ limit terms); computed from the
  // inverse even where P is indefinite (the literal flow may go there).
  double Cost(const Eigen::VectorXd& x) const;
  // Gradient; inactive slots get 0.
  void Gradient(const Eigen::VectorXd& x, Eigen::VectorXd* gradient) const;
  // Gradient and the 4x4 Hessian block per contact (identity on inactive
  // slots, so the blocks are invertible).
  double Derivatives(const Eigen::VectorXd& x, Eigen::VectorXd* gradient,
                     std::vector<Matrix4>* hessian) const;
  // The same from the general formulas (-tr(Y E_j), 2 tr(Y E_s X E_t) with
  // Y = P^-1 W_i P^-1): slower, kept as the tests' reference.
  double DerivativesByTraces(const Eigen::VectorXd& x, Eigen::VectorXd* gradient,
                             std::vector<Matrix4>* hessian) const;

  // Adds mu * sum_i (-log(f3^2 - |v|^2) - log(f_max - f3)), a
  // self-concordant log barrier of the tightened cones, to Cost, Gradient
  // and Derivatives. 0 (the default) is psi itself; Newton's path following
  // (newton.cc) uses mu > 0 from far starts.
  void set_log_barrier(double mu) { log_barrier_ = mu; }
  double log_barrier() const { return log_barrier_; }
  // The log barrier's degree: mu * degree bounds its share of the cost gap.
  double LogBarrierDegree() const;

  // ||E_j||_F^2 for each slot: the metric of vec(P) space in force space.
  Eigen::VectorXd FrobeniusWeights() const;
  // max |entry| of vec(P(d)) for a direction d: eq. (22)'s normaliser.
  double MaxAbsEntry(const Eigen::VectorXd& d) const;

 private:
  std::vector<ConeBlock> blocks_;
  double sigma_ = 1.0;
  double log_barrier_ = 0.0;
};

// Eq. (2)'s factor for a friction coefficient: alpha from mu, beta from the
// torsional one (1 / c under Coulomb's reading, sqrt(1 / c) under the paper's).
double ConeFactor(FrictionConvention convention, double coefficient);
// rho of eq. (4) of one contact force (4 slots), untightened.
double ContactMargin(const ContactFrame& frame, const double* force);
// rho_i of eq. (4), untightened.
Eigen::VectorXd Margins(const GraspModel& model, const Eigen::VectorXd& x);
// The same into *rho, reusing its storage.
void Margins(const GraspModel& model, const Eigen::VectorXd& x, Eigen::VectorXd* rho);
// min_i rho_i, without forming the vector.
double MinMargin(const GraspModel& model, const Eigen::VectorXd& x);
ForceMatrix ToForceMatrix(const Eigen::VectorXd& x);
// The flat forces seen as k x 4 rows, without a copy.
inline Eigen::Map<const ForceMatrix> ForceRows(const Eigen::VectorXd& x) {
  return Eigen::Map<const ForceMatrix>(x.data(), x.size() / 4, 4);
}

}  // namespace grasp::internal
