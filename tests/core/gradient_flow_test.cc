// Eq. (22): the O(k) flow against the literal dense one, and its properties.
#include <gtest/gtest.h>

#include "grasp/core/grasp_model.h"
#include "grasp/core/solver.h"
#include "support/dense_flow.h"
#include "support/grasps.h"

namespace grasp {
namespace {

Eigen::VectorXd Flat(const ForceMatrix& f) {
  return Eigen::Map<const Eigen::VectorXd>(f.data(), f.size());
}

SolverOptions FlowOptions(double rho_d) {
  SolverOptions o = testing::PaperOptions();
  o.method = Method::kGradientFlow;
  o.initial_margin = rho_d;
  return o;
}

TEST(GradientFlow, EveryIterateBalancesTheWrench) {
  const Grasp g = testing::PaperGrasp();
  const Wrench w = testing::PaperGravity();
  GraspModel m;
  std::string error;
  ASSERT_TRUE(GraspModel::Build(g, FrictionConvention::kPaper, &m, &error));
  int iterates = 0;
  const SolveSummary s = Solve(g, w, FlowOptions(0.0), nullptr, [&](const IterationEvent& e) {
    if (e.phase == Phase::kOptimize) {
      ++iterates;
      const Vector6d r = m.Apply(Flat(e.forces)) + w.AsVector();
      EXPECT_LE(r.norm(), 1e-9) << "iteration " << e.index;
    }
    return true;
  });
  EXPECT_EQ(iterates, 300);
  EXPECT_EQ(s.iterations, 300);
  EXPECT_LE(s.equilibrium_residual, 1e-9);
}

// The paper's phenomenon (Fig. 2(c)): from the zero-margin start the fourth
// finger's margin turns negative during the flow, and the detector says so.
TEST(GradientFlow, ZeroMarginStartLetsContactFourSlip) {
  bool negative = false;
  const SolveSummary s = Solve(testing::PaperGrasp(), testing::PaperGravity(), FlowOptions(0.0),
                               nullptr, [&](const IterationEvent& e) {
                                 if (e.phase == Phase::kOptimize && e.margins[3] < 0)
                                   negative = true;
                                 return true;
                               });
  EXPECT_TRUE(negative);
  bool reported = false;
  for (const ContactViolation& v : s.violations) {
    if (v.contact == 3) {
      reported = true;
      EXPECT_GT(v.first_iteration, 1);
      EXPECT_LE(v.first_iteration, v.last_iteration);
      EXPECT_LE(v.last_iteration, 300);
    }
  }
  EXPECT_TRUE(reported);
}

// From the 20 % start the flow heads where the paper's printed answer lies:
// the direction of travel agrees with the paper's f_inf - f0 (the end point
// itself is not reproducible from eq. 22 as printed; see docs/paper-notes.md).
TEST(GradientFlow, HeadsTowardsThePapersAnswer) {
  const SolveSummary s = Solve(testing::PaperGrasp(), testing::PaperGravity(), FlowOptions(0.2));
  ASSERT_TRUE(s.ok()) << s.message;
  Eigen::VectorXd paper_inf(16);
  paper_inf << 1.0690, -0.9872, 2.0839, -0.0031, -0.0306, 3.7720, 7.2506, 0.0277, 0.4383, 4.1793,
      9.1604, -0.0336, -3.0074, -1.5640, 6.1661, 0.0103;
  const Eigen::VectorXd f0 = Flat(s.initial.forces);
  const Eigen::VectorXd ours = Flat(s.forces) - f0;
  const Eigen::VectorXd theirs = paper_inf - f0;
  EXPECT_GT(ours.dot(theirs) / (ours.norm() * theirs.norm()), 0.95);
}

TEST(GradientFlow, ConstraintProjectorEqualsStructureProjector) {
  GraspModel m;
  std::string error;
  ASSERT_TRUE(GraspModel::Build(testing::PaperGrasp(), FrictionConvention::kPaper, &m, &error));
  const testing::DenseGradientFlow literal(m, 1.0, 1e-3,
                                           testing::DenseGradientFlow::Projector::kFromConstraints);
  const testing::DenseGradientFlow basis(m, 1.0, 1e-3,
                                         testing::DenseGradientFlow::Projector::kFromBasis);
  EXPECT_LT((literal.projector() - basis.projector()).cwiseAbs().maxCoeff(), 1e-9);
}

// The O(k) flow reproduces the literal dense eq. (22), iterate by iterate.
TEST(GradientFlow, MatchesTheLiteralDenseFlow) {
  for (const Wrench& w : {testing::PaperGravity(), testing::PaperExternalWrench()}) {
    const Grasp g = testing::PaperGrasp();
    GraspModel m;
    std::string error;
    ASSERT_TRUE(GraspModel::Build(g, FrictionConvention::kPaper, &m, &error));
    const testing::DenseGradientFlow dense(m, 1.0, 1e-3,
                                           testing::DenseGradientFlow::Projector::kFromConstraints);
    std::vector<Eigen::VectorXd> fast;
    const SolveSummary s = Solve(g, w, FlowOptions(0.2), nullptr, [&](const IterationEvent& e) {
      if (e.phase == Phase::kOptimize) fast.push_back(Flat(e.forces));
      return true;
    });
    ASSERT_EQ(fast.size(), 300u);
    Eigen::MatrixXd p = dense.PFromForces(Flat(s.initial.forces));
    for (int it = 0; it < 300; ++it) {
      dense.Step(&p, 0.05);
      const Eigen::VectorXd f = dense.ForcesFromP(p);
      ASSERT_LT((f - fast[it]).norm(), 1e-8 * f.norm()) << "iteration " << it + 1;
    }
    // P stays structured: the dense iterate is exactly P(f).
    EXPECT_LT((p - dense.PFromForces(dense.ForcesFromP(p))).norm(), 1e-9 * p.norm());
  }
}

TEST(GradientFlow, MarginFloorHoldsAtEveryIterate) {
  SolverOptions o = FlowOptions(0.3);
  o.margin_floor = 0.1;
  double worst = 1.0;
  const SolveSummary s = Solve(testing::PaperGrasp(), testing::PaperGravity(), o, nullptr,
                               [&](const IterationEvent& e) {
                                 if (e.phase == Phase::kOptimize)
                                   worst = std::min(worst, e.margins.minCoeff());
                                 return true;
                               });
  ASSERT_TRUE(s.ok()) << s.message;
  EXPECT_GE(worst, 0.1);
  EXPECT_TRUE(s.violations.empty());
}

}  // namespace
}  // namespace grasp
