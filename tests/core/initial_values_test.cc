// The paper's section 5 safe initial values, from its own 4-decimal inputs.
#include <gtest/gtest.h>

#include "grasp/core/solver.h"
#include "support/grasps.h"

namespace grasp {
namespace {

SolveSummary Initial(const Wrench& w, double rho_d) {
  SolverOptions o = testing::PaperOptions();
  o.method = Method::kInitialOnly;
  o.initial_margin = rho_d;
  return Solve(testing::PaperGrasp(), w, o);
}

void ExpectForces(const ForceMatrix& f, const std::vector<double>& expected) {
  ASSERT_EQ(f.size(), static_cast<Eigen::Index>(expected.size()));
  for (int i = 0; i < f.rows(); ++i) {
    for (int j = 0; j < 4; ++j) {
      EXPECT_NEAR(f(i, j), expected[4 * i + j], 1e-3) << "contact " << i << " component " << j;
    }
  }
}

TEST(PaperInitialValues, GravityZeroMarginTakes65Iterations) {
  const SolveSummary s = Initial(testing::PaperGravity(), 0.0);
  ASSERT_EQ(s.status, Status::kOptimal) << s.message;
  EXPECT_EQ(s.initial.iterations, 65);
  EXPECT_EQ(s.initial.initializer, Initializer::kPaperIteration);
  // Section 5.1; the paper prints "-2.00636.7365" for -2.0063, 6.7365.
  ExpectForces(s.initial.forces,
               {1.8817, -1.3927, 5.4983, -0.0063, -1.1667, 4.3946, 8.7914, 0.0143, 1.6005, 4.949,
                10.082, -0.0173, -4.2103, -2.0063, 6.7365, 0.0117});
  EXPECT_GE(s.initial.margins.minCoeff(), 0.0);
  EXPECT_EQ(s.forces, s.initial.forces);
}

TEST(PaperInitialValues, GravityTwentyPercentMargin) {
  const SolveSummary s = Initial(testing::PaperGravity(), 0.2);
  ASSERT_EQ(s.status, Status::kOptimal) << s.message;
  ExpectForces(s.initial.forces,
               {3.2296, -2.5268, 11.4984, -0.0063, -2.5501, 7.6842, 16.9618, 0.0143, 3.3656, 8.2386,
                19.6768, -0.0173, -6.9826, -3.6801, 14.1611, 0.0117});
  EXPECT_GE(s.initial.margins.minCoeff(), 0.2);
}

TEST(PaperInitialValues, ExternalWrenchTakes75Iterations) {
  const SolveSummary s = Initial(testing::PaperExternalWrench(), 0.2);
  ASSERT_EQ(s.status, Status::kOptimal) << s.message;
  EXPECT_EQ(s.initial.iterations, 75);
  ExpectForces(s.initial.forces,
               {4.3725, -3.7239, 15.6440, -0.0049, -3.3327, 10.4442, 21.7662, 0.018, 4.4708,
                10.3838, 27.0187, -0.0177, -8.8669, -5.3194, 18.5655, 0.007});
  EXPECT_GE(s.initial.margins.minCoeff(), 0.2);
}

// The closed form must give exactly what the literal loop of eqs. (12)-(16)
// gives: same count, same forces, including the torsion condition.
TEST(PaperInitialValues, ClosedFormMatchesLiteralLoop) {
  std::mt19937 rng(7);
  int compared = 0;
  for (int trial = 0; trial < 200; ++trial) {
    const Grasp g = testing::SurfaceGrasp(testing::Shape::kSphere, 4 + trial % 6,
                                          ContactModel::kSoftFinger, 0.05, &rng);
    const Wrench w = testing::RandomWrench(2.0, 0.05, &rng);
    const double rho_d = 0.1 * (trial % 4);
    SolverOptions o = testing::PaperOptions();
    o.method = Method::kInitialOnly;
    o.initial_margin = rho_d;
    std::vector<IterationEvent> trace;
    const SolveSummary s = Solve(g, w, o, nullptr, [&](const IterationEvent& e) {
      trace.push_back(e);
      return true;
    });
    if (s.initial.initializer != Initializer::kPaperIteration) continue;
    ++compared;
    ASSERT_EQ(static_cast<int>(trace.size()), s.initial.iterations);
    // Literal detector on every traced iterate: fails before, passes at the end.
    for (size_t j = 0; j < trace.size(); ++j) {
      bool pass = true;
      for (int i = 0; i < static_cast<int>(g.contacts.size()); ++i) {
        const Eigen::Vector4d f = trace[j].forces.row(i).transpose();
        const Contact& c = g.contacts[i];
        pass = pass && f[2] > 0 &&
               SafetyMargin(c.model, FrictionConvention::kPaper, c.friction, c.torsional_friction,
                            f) >= rho_d &&
               std::abs(f[3]) <= c.torsional_friction * f[2];
      }
      EXPECT_EQ(pass, j + 1 == trace.size()) << "trial " << trial << " j " << j;
    }
    EXPECT_TRUE(trace.back().forces.isApprox(s.initial.forces, 1e-12));
  }
  EXPECT_GT(compared, 50);
}

}  // namespace
}  // namespace grasp
