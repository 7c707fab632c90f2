// A validated grasp: contact frames, the grasp matrix G of eq. (5) and a
// numerically stable pseudo-inverse, all in O(k) memory.
//
// Forces are stored flat, four slots per contact [t, tau, n, torsion]; slots a
// contact model lacks are "inactive": their columns of G are zero and every
// algorithm keeps them at zero.
#pragma once

#include <Eigen/Core>
#include <array>
#include <string>
#include <vector>

#include "grasp/core/types.h"

namespace grasp {

struct ContactFrame {
  ContactModel model = ContactModel::kSoftFinger;
  Eigen::Vector3d position, tangent, bitangent, normal;
  double friction = 0.0;
  double torsional_friction = 0.0;
  // Eq. (2)'s factors: sqrt(1 / mu), sqrt(1 / mu_t) under the paper's
  // convention; 1 / mu, 1 / gamma under Coulomb's.
  double alpha = 0.0;
  double beta = 0.0;
  double max_normal_force = 0.0;  // 0: none
  std::array<bool, 4> active{};   // which of [t, tau, n, torsion] exist
};

class GraspModel {
 public:
  // Validates the grasp. On failure returns false and sets *error to a
  // message naming the contact index and the field.
  static bool Build(const Grasp& grasp, FrictionConvention convention, GraspModel* model,
                    std::string* error);

  FrictionConvention convention() const { return convention_; }
  // Multiplies every normal-force limit (a solve works in units of the load).
  void ScaleNormalLimits(double factor);
  // Sets every normal-force limit back to the grasp's, for a model built from
  // this grasp (a solver reuses the model of a grasp solved again).
  void RestoreNormalLimits(const Grasp& grasp);

  int contact_count() const { return static_cast<int>(frames_.size()); }
  int size() const { return 4 * contact_count(); }
  const std::vector<ContactFrame>& frames() const { return frames_; }
  const ContactFrame& frame(int i) const { return frames_[i]; }

  // G of eq. (5): 6 x 4k, inactive columns zero.
  const Eigen::Matrix<double, 6, Eigen::Dynamic>& matrix() const { return g_; }
  int rank() const { return rank_; }
  // The dimension of {f : G f = 0} over the active slots (the internal
  // forces): 0 where equilibrium leaves one force.
  int internal_force_dimension() const { return static_cast<int>(active_.sum()) - rank_; }

  // G f.
  Vector6d Apply(const Eigen::VectorXd& f) const;
  // The minimum-norm solution of G f = w, i.e. G^+ w.
  Eigen::VectorXd PseudoInverseApply(const Vector6d& w) const;
  // *x -= G^+ w, without temporaries.
  void SubtractPseudoInverse(const Vector6d& w, Eigen::VectorXd* x) const;
  // *f -= G^+ (G f - rhs): f put back onto G f = rhs by its least change
  // (forces built from a search's point balance the load only nearly).
  void PutOntoEquilibrium(const Vector6d& rhs, Eigen::VectorXd* f) const;
  // (I - G^+ G) x: projection onto the internal forces (null space of G).
  Eigen::VectorXd ProjectToNullSpace(const Eigen::VectorXd& x) const;
  // The same in place (no temporary of size 4k at full rank).
  void ProjectToNullSpace(Eigen::VectorXd* x) const;
  // Largest relative distance of w from the range of G (0 when rank 6).
  double RangeResidual(const Vector6d& w) const;

  // Characteristic length used to balance the torque rows against the force
  // rows; it changes neither the solution set nor G^+ w.
  double length_scale() const { return length_scale_; }
  // D G and D w with D = diag(1, 1, 1, 1/L, 1/L, 1/L): the balanced rows
  // every algorithm uses for G's equality constraints.
  const Eigen::Matrix<double, 6, Eigen::Dynamic>& scaled_matrix() const { return scaled_g_; }
  Vector6d ScaleRows(const Vector6d& w) const { return row_scale_.cwiseProduct(w); }

 private:
  std::vector<ContactFrame> frames_;
  Eigen::Matrix<double, 6, Eigen::Dynamic> g_;
  Eigen::Matrix<double, 6, Eigen::Dynamic> scaled_g_;  // D G
  Vector6d row_scale_ = Vector6d::Ones();              // diagonal of D
  Eigen::Matrix<double, Eigen::Dynamic, 6> q_;         // orthonormal basis of range(G^T)
  Eigen::Matrix<double, 6, 6> r_inv_t_;                // maps scaled w to Q coordinates
  Eigen::VectorXd active_;                             // 1 on active slots, 0 on inactive ones
  double length_scale_ = 1.0;
  int rank_ = 0;
  FrictionConvention convention_ = FrictionConvention::kCoulomb;
};

}  // namespace grasp
