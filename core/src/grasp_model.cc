#include "grasp/core/grasp_model.h"

#include <Eigen/Geometry>
#include <Eigen/LU>
#include <Eigen/QR>
#include <cmath>
#include <sstream>

#include "friction_cone.h"

namespace grasp {
namespace {

constexpr double kOrthonormalTolerance = 1e-3;
constexpr double kRankTolerance = 1e-10;
// Beyond this, squares and sums of positions (the torque rows of G, the
// length scale) overflow to infinity long before any physical grasp.
constexpr double kMaxCoordinate = 1e100;

bool Finite(const Eigen::Vector3d& v) { return v.allFinite(); }

std::string Field(int index, const char* field, const std::string& what) {
  std::ostringstream out;
  out << "contact " << index << ": " << field << " " << what;
  return out.str();
}

// Unit vector orthogonal to n, from the world axis least aligned with it.
Eigen::Vector3d AnyTangent(const Eigen::Vector3d& n) {
  Eigen::Index axis = 0;
  n.cwiseAbs().minCoeff(&axis);
  Eigen::Vector3d a = Eigen::Vector3d::Unit(axis);
  return (a - a.dot(n) * n).normalized();
}

}  // namespace

const char* ContactModelName(ContactModel model) {
  switch (model) {
    case ContactModel::kSoftFinger:
      return "SOFT_FINGER";
    case ContactModel::kHardFinger:
      return "HARD_FINGER";
    case ContactModel::kFrictionless:
      return "FRICTIONLESS";
  }
  return "UNKNOWN";
}

int ComponentCount(ContactModel model) {
  switch (model) {
    case ContactModel::kSoftFinger:
      return 4;
    case ContactModel::kHardFinger:
      return 3;
    case ContactModel::kFrictionless:
      return 1;
  }
  return 0;
}

const char* FrictionConventionName(FrictionConvention convention) {
  switch (convention) {
    case FrictionConvention::kCoulomb:
      return "COULOMB";
    case FrictionConvention::kPaper:
      return "PAPER";
  }
  return "UNKNOWN";
}

bool GraspModel::Build(const Grasp& grasp, FrictionConvention convention, GraspModel* model,
                       std::string* error) {
  if (convention != FrictionConvention::kCoulomb && convention != FrictionConvention::kPaper) {
    *error = "options.friction_convention is not a known convention";
    return false;
  }
  model->convention_ = convention;
  const int k = static_cast<int>(grasp.contacts.size());
  if (k == 0) {
    *error = "grasp has no contacts";
    return false;
  }
  model->frames_.clear();
  model->frames_.reserve(k);
  for (int i = 0; i < k; ++i) {
    const Contact& c = grasp.contacts[i];
    ContactFrame f;
    f.model = c.model;
    if (c.model != ContactModel::kSoftFinger && c.model != ContactModel::kHardFinger &&
        c.model != ContactModel::kFrictionless) {
      *error = Field(i, "model", "is not a known contact model");
      return false;
    }
    if (!Finite(c.position)) {
      *error = Field(i, "position", "is not finite");
      return false;
    }
    if (c.position.cwiseAbs().maxCoeff() > kMaxCoordinate) {
      *error = Field(i, "position",
                     "is too large: a coordinate beyond 1e100 overflows the grasp matrix");
      return false;
    }
    if (!Finite(c.normal)) {
      *error = Field(i, "normal", "is not finite");
      return false;
    }
    const double normal_length = c.normal.norm();
    if (!(normal_length > 1e-12)) {
      *error = Field(i, "normal", "is zero");
      return false;
    }
    f.position = c.position;
    f.normal = c.normal / normal_length;

    const bool has_friction = c.model != ContactModel::kFrictionless;
    if (has_friction && !(std::isfinite(c.friction) && c.friction > 0.0)) {
      *error = Field(i, "friction", "must be finite and > 0");
      return false;
    }
    if (c.model == ContactModel::kSoftFinger &&
        !(std::isfinite(c.torsional_friction) && c.torsional_friction > 0.0)) {
      *error = Field(i, "torsional_friction", "must be finite and > 0");
      return false;
    }
    if (!(std::isfinite(c.max_normal_force) && c.max_normal_force >= 0.0)) {
      *error = Field(i, "max_normal_force", "must be finite and >= 0 (0: none)");
      return false;
    }

    // Tangent frame: given vectors are checked, missing ones are built.
    if (c.tangent) {
      if (!Finite(*c.tangent) || !(c.tangent->norm() > 1e-12)) {
        *error = Field(i, "tangent", "is zero or not finite");
        return false;
      }
      f.tangent = c.tangent->normalized();
      if (std::abs(f.tangent.dot(f.normal)) > kOrthonormalTolerance) {
        *error = Field(i, "tangent", "is not orthogonal to the normal");
        return false;
      }
    }
    if (c.bitangent) {
      if (!Finite(*c.bitangent) || !(c.bitangent->norm() > 1e-12)) {
        *error = Field(i, "bitangent", "is zero or not finite");
        return false;
      }
      f.bitangent = c.bitangent->normalized();
      if (std::abs(f.bitangent.dot(f.normal)) > kOrthonormalTolerance) {
        *error = Field(i, "bitangent", "is not orthogonal to the normal");
        return false;
      }
    }
    if (c.tangent && c.bitangent) {
      if (std::abs(f.tangent.dot(f.bitangent)) > kOrthonormalTolerance) {
        *error = Field(i, "bitangent", "is not orthogonal to the tangent");
        return false;
      }
    } else if (c.tangent) {
      f.bitangent = f.normal.cross(f.tangent);
    } else if (c.bitangent) {
      f.tangent = f.bitangent.cross(f.normal);
    } else {
      f.tangent = AnyTangent(f.normal);
      f.bitangent = f.normal.cross(f.tangent);
    }

    f.friction = has_friction ? c.friction : 0.0;
    f.torsional_friction = c.model == ContactModel::kSoftFinger ? c.torsional_friction : 0.0;
    if (has_friction) f.alpha = internal::ConeFactor(convention, c.friction);
    if (c.model == ContactModel::kSoftFinger) {
      f.beta = internal::ConeFactor(convention, c.torsional_friction);
    }
    f.max_normal_force = c.max_normal_force;
    f.active = {has_friction, has_friction, true, c.model == ContactModel::kSoftFinger};
    model->frames_.push_back(f);
  }

  // G of eq. (5).
  const int n = 4 * k;
  model->g_.setZero(6, n);
  double sum_r2 = 0.0;
  for (int i = 0; i < k; ++i) {
    const ContactFrame& f = model->frames_[i];
    const Eigen::Vector3d* dirs[3] = {&f.tangent, &f.bitangent, &f.normal};
    for (int j = 0; j < 3; ++j) {
      if (!f.active[j]) continue;
      model->g_.block<3, 1>(0, 4 * i + j) = *dirs[j];
      model->g_.block<3, 1>(3, 4 * i + j) = f.position.cross(*dirs[j]);
    }
    if (f.active[3]) model->g_.block<3, 1>(3, 4 * i + 3) = f.normal;
    sum_r2 += f.position.squaredNorm();
  }
  model->active_.setZero(n);
  for (int i = 0; i < k; ++i) {
    for (int j = 0; j < 4; ++j) model->active_[4 * i + j] = model->frames_[i].active[j];
  }
  const double length = std::sqrt(sum_r2 / k);
  model->length_scale_ = length > 1e-12 ? length : 1.0;

  // Pseudo-inverse through a thin QR factorisation of the row-scaled G^T,
  // (D G)^T = Q R by Gram-Schmidt with reorthogonalisation (as accurate as
  // Householder for 6 columns, and O(k) with no n x n work): G^+ w =
  // Q R^-T D w. Row scaling changes neither the solution set of G f = w nor
  // its minimum-norm element.
  model->row_scale_ = Vector6d::Ones();
  model->row_scale_.tail<3>().setConstant(1.0 / model->length_scale_);
  model->scaled_g_ = model->row_scale_.asDiagonal() * model->g_;
  Eigen::Matrix<double, Eigen::Dynamic, 6>& q = model->q_;
  q = model->scaled_g_.transpose();
  const double largest = q.colwise().norm().maxCoeff();
  Eigen::Matrix<double, 6, 6> r = Eigen::Matrix<double, 6, 6>::Zero();
  bool full_rank = largest > 0.0;
  for (int j = 0; j < 6 && full_rank; ++j) {
    for (int pass = 0; pass < 2; ++pass) {
      for (int i = 0; i < j; ++i) {
        const double c = q.col(i).dot(q.col(j));
        q.col(j) -= c * q.col(i);
        r(i, j) += c;
      }
    }
    r(j, j) = q.col(j).norm();
    if (!(r(j, j) > kRankTolerance * largest)) {
      full_rank = false;
      break;
    }
    q.col(j) /= r(j, j);
  }
  if (full_rank) {
    model->rank_ = 6;
    // Inactive slots have zero columns in G: their rows of Q are exactly
    // zero, so no algorithm moves them by round-off.
    const Eigen::Matrix<double, 6, 6> d = model->row_scale_.asDiagonal();
    model->r_inv_t_ = r.transpose().triangularView<Eigen::Lower>().solve(d);
  } else {
    // Rare: report the true rank (the solve stops with INFEASIBLE_WRENCH).
    Eigen::CompleteOrthogonalDecomposition<Eigen::MatrixXd> cod(model->scaled_g_);
    cod.setThreshold(kRankTolerance);
    model->rank_ = static_cast<int>(cod.rank());
    if (model->rank_ == 6) model->rank_ = 5;  // numerically deficient
    model->q_.resize(0, 6);
    model->r_inv_t_.setZero();
  }
  return true;
}

void GraspModel::RestoreNormalLimits(const Grasp& grasp) {
  for (int i = 0; i < contact_count(); ++i) {
    frames_[i].max_normal_force = grasp.contacts[i].max_normal_force;
  }
}

void GraspModel::ScaleNormalLimits(double factor) {
  for (ContactFrame& f : frames_) f.max_normal_force *= factor;
}

Vector6d GraspModel::Apply(const Eigen::VectorXd& f) const { return g_ * f; }

Eigen::VectorXd GraspModel::PseudoInverseApply(const Vector6d& w) const {
  if (rank_ < 6) {
    return g_.completeOrthogonalDecomposition().solve(w);
  }
  return q_ * (r_inv_t_ * w);
}

void GraspModel::SubtractPseudoInverse(const Vector6d& w, Eigen::VectorXd* x) const {
  if (rank_ < 6) {
    *x -= PseudoInverseApply(w);
    return;
  }
  const Vector6d y = r_inv_t_ * w;
  x->noalias() -= q_ * y;
}

void GraspModel::PutOntoEquilibrium(const Vector6d& rhs, Eigen::VectorXd* f) const {
  *f -= PseudoInverseApply(Apply(*f) - rhs);
}

Eigen::VectorXd GraspModel::ProjectToNullSpace(const Eigen::VectorXd& x) const {
  if (rank_ < 6) {
    Eigen::MatrixXd pinv = g_.completeOrthogonalDecomposition().pseudoInverse();
    return x - pinv * (g_ * x);
  }
  return x - q_ * (q_.transpose() * x);
}

void GraspModel::ProjectToNullSpace(Eigen::VectorXd* x) const {
  if (rank_ < 6) {
    *x = ProjectToNullSpace(*x);
    return;
  }
  const Vector6d y = q_.transpose() * *x;
  x->noalias() -= q_ * y;
}

double GraspModel::RangeResidual(const Vector6d& w) const {
  if (rank_ == 6) return 0.0;
  const auto& gs = scaled_g_;
  const Vector6d ws = ScaleRows(w);
  const Eigen::VectorXd x = gs.completeOrthogonalDecomposition().solve(ws);
  const double scale = std::max(ws.norm(), 1e-300);
  return (gs * x - ws).norm() / scale;
}

}  // namespace grasp
