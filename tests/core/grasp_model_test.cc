#include "grasp/core/grasp_model.h"

#include <gtest/gtest.h>

#include <Eigen/Geometry>
#include <Eigen/QR>

#include "support/grasps.h"

namespace grasp {
namespace {

TEST(GraspModel, PaperGraspMatrixFollowsEquationFive) {
  GraspModel m;
  std::string error;
  ASSERT_TRUE(GraspModel::Build(testing::PaperGrasp(), FrictionConvention::kPaper, &m, &error))
      << error;
  EXPECT_EQ(m.rank(), 6);
  const ContactFrame& f = m.frame(3);
  const Eigen::MatrixXd g = m.matrix();
  const Eigen::Vector3d force_col = g.col(14).head<3>(), torque_col = g.col(14).tail<3>();
  EXPECT_TRUE(force_col.isApprox(f.normal));
  EXPECT_TRUE(torque_col.isApprox(f.position.cross(f.normal)));
  EXPECT_TRUE(g.col(15).head<3>().isZero());
  const Eigen::Vector3d torsion_col = g.col(15).tail<3>();
  EXPECT_TRUE(torsion_col.isApprox(f.normal));
}

TEST(GraspModel, PseudoInverseMatchesDenseAndProjectsOntoNullSpace) {
  std::mt19937 rng(3);
  for (ContactModel model : {ContactModel::kSoftFinger, ContactModel::kHardFinger}) {
    const Grasp grasp = testing::SurfaceGrasp(testing::Shape::kBox, 9, model, 40.0, &rng);
    GraspModel m;
    std::string error;
    ASSERT_TRUE(GraspModel::Build(grasp, FrictionConvention::kPaper, &m, &error)) << error;
    ASSERT_EQ(m.rank(), 6);
    const Eigen::MatrixXd g = m.matrix();
    const Eigen::MatrixXd pinv = g.completeOrthogonalDecomposition().pseudoInverse();
    const Vector6d w = testing::RandomWrench(3.0, 50.0, &rng).AsVector();
    EXPECT_LT((m.PseudoInverseApply(w) - pinv * w).norm(), 1e-10 * (pinv * w).norm());
    const Eigen::VectorXd x = Eigen::VectorXd::Random(m.size());
    const Eigen::VectorXd nx = m.ProjectToNullSpace(x);
    EXPECT_LT((g * nx).norm(), 1e-10 * x.norm() * g.norm());
    EXPECT_LT((m.ProjectToNullSpace(nx) - nx).norm(), 1e-12 * x.norm());
  }
}

// The least change that balances the load: after it G f = rhs, and the
// change lies in G's row space (its internal part is zero), so f's own
// internal forces are kept.
TEST(GraspModel, PutOntoEquilibriumBalancesTheLoadKeepingTheInternalForces) {
  std::mt19937 rng(11);
  for (ContactModel model : {ContactModel::kSoftFinger, ContactModel::kHardFinger}) {
    const Grasp grasp = testing::SurfaceGrasp(testing::Shape::kCylinder, 6, model, 2.0, &rng);
    GraspModel m;
    std::string error;
    ASSERT_TRUE(GraspModel::Build(grasp, FrictionConvention::kCoulomb, &m, &error)) << error;
    ASSERT_EQ(m.rank(), 6);
    const Vector6d rhs = testing::RandomWrench(3.0, 1.0, &rng).AsVector();
    const Eigen::VectorXd f0 = 5.0 * Eigen::VectorXd::Random(m.size());
    Eigen::VectorXd f = f0;
    m.PutOntoEquilibrium(rhs, &f);
    const double terms = m.matrix().norm() * f.norm();
    EXPECT_LT((m.Apply(f) - rhs).norm(), 1e-13 * terms);
    EXPECT_LT(m.ProjectToNullSpace(Eigen::VectorXd(f - f0)).norm(), 1e-12 * f0.norm());
    EXPECT_GT((f - f0).norm(), 1e-3);  // the random force did not balance it
  }
}

TEST(GraspModel, BuildsRightHandedFramesWhenTangentsAreAbsent) {
  std::mt19937 rng(5);
  const Grasp grasp =
      testing::SurfaceGrasp(testing::Shape::kSphere, 12, ContactModel::kSoftFinger, 1.0, &rng);
  GraspModel m;
  std::string error;
  ASSERT_TRUE(GraspModel::Build(grasp, FrictionConvention::kPaper, &m, &error));
  for (const ContactFrame& f : m.frames()) {
    EXPECT_NEAR(f.tangent.norm(), 1.0, 1e-12);
    EXPECT_NEAR(f.tangent.dot(f.normal), 0.0, 1e-12);
    EXPECT_TRUE(f.tangent.cross(f.bitangent).isApprox(f.normal, 1e-12));
  }
}

TEST(GraspModel, DetectsRankDeficiency) {
  Grasp grasp;
  for (int i = 0; i < 3; ++i) {  // three frictionless contacts: rank 3
    Contact c;
    c.position = Eigen::Vector3d::Unit(i);
    c.normal = -Eigen::Vector3d::Unit(i);
    c.model = ContactModel::kFrictionless;
    grasp.contacts.push_back(c);
  }
  GraspModel m;
  std::string error;
  ASSERT_TRUE(GraspModel::Build(grasp, FrictionConvention::kPaper, &m, &error));
  EXPECT_EQ(m.rank(), 3);
}

}  // namespace
}  // namespace grasp
