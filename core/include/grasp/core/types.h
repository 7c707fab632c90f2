// Input types of the grasp force optimizer: contacts, grasps and wrenches.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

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

// Number of force components a contact of this model transmits.
int ComponentCount(ContactModel model);

struct Contact {
  Eigen::Vector3d position = Eigen::Vector3d::Zero();  // r_i, object frame
  Eigen::Vector3d normal = Eigen::Vector3d::Zero();    // inward, need not be unit
  // Optional tangents t_i and tau_i. When absent a right-handed orthonormal
  // frame (t, tau, n) is built. When given they must be orthonormal with n to
  // 1e-3 after normalising (the paper's inputs are rounded to 4 decimals).
  std::optional<Eigen::Vector3d> tangent;
  std::optional<Eigen::Vector3d> bitangent;
  ContactModel model = ContactModel::kSoftFinger;
  double friction = 0.0;            // mu_i > 0 (hard and soft fingers)
  double torsional_friction = 0.0;  // mu_t,i > 0 (soft fingers)
  double max_normal_force = 0.0;    // upper limit on f3; 0 means none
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
