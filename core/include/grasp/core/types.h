// Input types of the grasp force optimizer: contacts, grasps and wrenches.
#pragma once

#include <Eigen/Core>
#include <optional>
#include <string>
#include <vector>

namespace grasp {

using Vector6d = Eigen::Matrix<double, 6, 1>;

// Forces of k contacts, one row per contact: [tangent, bitangent, normal,
// torsion] (the paper's f1, f2, f3, f4). Components a contact model does not
// have are zero.
using ForceMatrix = Eigen::Matrix<double, Eigen::Dynamic, 4, Eigen::RowMajor>;

enum class ContactModel {
  kSoftFinger,    // 4 components: t, tau, n, torsion about n (the paper's case)
  kHardFinger,    // 3 components: t, tau, n
  kFrictionless,  // 1 component: n
};

const char* ContactModelName(ContactModel model);

// How a contact's friction coefficients are read.
//  kCoulomb (default): mu is Coulomb's coefficient, |f_t| <= mu f3: hard
//    finger f1^2 + f2^2 <= mu^2 f3^2; soft finger (f1^2 + f2^2)/mu^2 +
//    f4^2/gamma^2 <= f3^2, with gamma = torsional_friction a length (the
//    torsional moment per unit normal force).
//  kPaper: eqs. (1)-(2) of the paper, (f1^2 + f2^2)/mu + f4^2/mu_t <= f3^2,
//    i.e. alpha = sqrt(1/mu), beta = sqrt(1/mu_t).
enum class FrictionConvention { kCoulomb, kPaper };

const char* FrictionConventionName(FrictionConvention convention);

// Number of force components a contact of this model transmits.
int ComponentCount(ContactModel model);

struct Contact {
  Eigen::Vector3d position = Eigen::Vector3d::Zero();  // r_i, object frame
  Eigen::Vector3d normal = Eigen::Vector3d::Zero();    // inward, need not be unit
  // Optional tangents t_i and tau_i. When given they must be orthonormal with
  // n to 1e-3 after normalising (the paper's inputs are rounded to 4
  // decimals). When one is given the other completes a right-handed frame
  // (tau = n x t, or t = tau x n). When both are absent, t is the world axis
  // least aligned with n (x before y before z on ties), made orthogonal to n
  // and normalised, and tau = n x t.
  std::optional<Eigen::Vector3d> tangent;
  std::optional<Eigen::Vector3d> bitangent;
  ContactModel model = ContactModel::kSoftFinger;
  // mu_i > 0 (hard and soft fingers); read as FrictionConvention says.
  double friction = 0.0;
  // Soft fingers, > 0: gamma_i, a length, under kCoulomb; mu_t,i under kPaper.
  double torsional_friction = 0.0;
  double max_normal_force = 0.0;  // upper limit on f3; 0 means none
};

struct Grasp {
  std::vector<Contact> contacts;
};

// The external wrench f_e of eq. (6): equilibrium means G f + f_e = 0.
struct Wrench {
  Eigen::Vector3d force = Eigen::Vector3d::Zero();
  Eigen::Vector3d torque = Eigen::Vector3d::Zero();

  Vector6d AsVector() const {
    Vector6d w;
    w << force, torque;
    return w;
  }
};

}  // namespace grasp
