// Where the paper's one-direction iteration cannot reach the margin, the
// max-margin start can; where nothing can, the status says how far one gets.
#include <gtest/gtest.h>

#include "grasp/core/grasp_model.h"
#include "grasp/core/solver.h"
#include "support/grasps.h"

namespace grasp {
namespace {

Contact Hard(Eigen::Vector3d r, Eigen::Vector3d n) {
  Contact c;
  c.position = r;
  c.normal = n;
  c.model = ContactModel::kHardFinger;
  c.friction = 0.5;
  return c;
}

// Five hard fingers on a box [-1, 1]^3 under gravity: three under it, one on
// the +y face, one on the +x face.
Grasp FiveFingerBox() {
  Grasp g;
  g.contacts = {Hard({0.9, -0.3, -1}, {0, 0, 1}), Hard({-0.7, 0.5, -1}, {0, 0, 1}),
                Hard({-0.1, 0.5, -1}, {0, 0, 1}), Hard({0.5, 1, -0.9}, {0, -1, 0}),
                Hard({1, -0.6, 0}, {-1, 0, 0})};
  return g;
}

Wrench Gravity() {
  Wrench w;
  w.force = {0, 0, -1};
  return w;
}

TEST(MaxMarginStart, ProjectedNormalsLeaveContactsOutsideTheirCones) {
  GraspModel m;
  std::string error;
  ASSERT_TRUE(GraspModel::Build(FiveFingerBox(), FrictionConvention::kPaper, &m, &error));
  Eigen::VectorXd normals = Eigen::VectorXd::Zero(m.size());
  for (int i = 0; i < 5; ++i) normals[4 * i + 2] = 1.0;
  const Eigen::VectorXd h = m.ProjectToNullSpace(normals);
  int outside = 0;
  for (int i = 0; i < 5; ++i) {
    if (SafetyMargin(ContactModel::kHardFinger, FrictionConvention::kPaper, 0.5, 0,
                     h.segment<4>(4 * i)) < 0)
      ++outside;
  }
  EXPECT_GE(outside, 1);
}

TEST(MaxMarginStart, ReachesTheMarginThePaperIterationCannot) {
  for (double rho_d : {0.0, 0.18}) {
    SolverOptions o = testing::PaperOptions();
    o.method = Method::kInitialOnly;
    o.initial_margin = rho_d;
    const SolveSummary s = Solve(FiveFingerBox(), Gravity(), o);
    ASSERT_EQ(s.status, Status::kOptimal) << s.message;
    EXPECT_EQ(s.initial.initializer, Initializer::kMaxMargin);
    EXPECT_GT(s.min_margin, rho_d);
    EXPECT_LE(s.equilibrium_residual, 1e-9);
  }
}

TEST(MaxMarginStart, NewtonOptimisesFromIt) {
  SolverOptions o = testing::PaperOptions();
  o.initial_margin = 0.18;
  o.margin_floor = 0.1;
  const SolveSummary s = Solve(FiveFingerBox(), Gravity(), o);
  ASSERT_EQ(s.status, Status::kOptimal) << s.message;
  EXPECT_EQ(s.initial.initializer, Initializer::kMaxMargin);
  EXPECT_GE(s.min_margin, 0.1);
  EXPECT_LT(s.cost, Cost(FiveFingerBox(), Gravity(), s.initial.forces, o));
}

TEST(MaxMarginStart, ReportsTheLargestReachableMargin) {
  SolverOptions o = testing::PaperOptions();
  o.method = Method::kInitialOnly;
  o.initial_margin = 0.95;
  const SolveSummary s = Solve(FiveFingerBox(), Gravity(), o);
  ASSERT_EQ(s.status, Status::kMarginUnreachable);
  // Refused with a proof; the searches' best is stated as found (a lower
  // bound of the largest margin), here within 1e-3 of it.
  EXPECT_NE(s.message.find("0.95: the largest smallest margin found is"), std::string::npos)
      << s.message;
  // The reported best is itself reachable, and a bit more is not.
  EXPECT_GT(s.min_margin, 0.18);
  o.initial_margin = s.min_margin - 1e-3;
  EXPECT_EQ(Solve(FiveFingerBox(), Gravity(), o).status, Status::kOptimal);
  o.initial_margin = s.min_margin + 1e-3;
  EXPECT_EQ(Solve(FiveFingerBox(), Gravity(), o).status, Status::kMarginUnreachable);
}

TEST(MaxMarginStart, NothingReachesAnyMarginWhenFingersCannotPull) {
  // Lifting a box that is only touched from below.
  Grasp g;
  g.contacts = {Hard({0.5, 0.5, -1}, {0, 0, 1}), Hard({-0.5, 0.5, -1}, {0, 0, 1}),
                Hard({0, -0.5, -1}, {0, 0, 1})};
  Wrench up;
  up.force = {0, 0, 1};
  const SolveSummary s = Solve(g, up, SolverOptions());
  EXPECT_EQ(s.status, Status::kMarginUnreachable);
  EXPECT_NE(s.message.find("no force balancing the wrench lies inside every"), std::string::npos)
      << s.message;
}

}  // namespace
}  // namespace grasp
