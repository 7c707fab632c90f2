// White-box: the closed-form derivatives of psi against the general trace
// formulas and against finite differences of the cost.
#include "friction_cone.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <string>

#include "grasp/core/grasp_model.h"
#include "support/grasps.h"

namespace grasp::internal {
namespace {

// Cost differences against the gradient, gradient differences against the
// Hessian blocks, slot by slot.
void ExpectFiniteDifferences(const ConeSet& cones, const GraspModel& m, const Eigen::VectorXd& x,
                             const Eigen::VectorXd& g1, const std::vector<Matrix4>& h1) {
  for (int j = 0; j < x.size(); ++j) {
    if (!m.frame(j / 4).active[j % 4]) continue;
    const double step = 1e-6;
    Eigen::VectorXd xp = x, xm = x;
    xp[j] += step;
    xm[j] -= step;
    EXPECT_NEAR((cones.Cost(xp) - cones.Cost(xm)) / (2 * step), g1[j], 1e-6) << j;
    Eigen::VectorXd gp, gm;
    cones.Gradient(xp, &gp);
    cones.Gradient(xm, &gm);
    const Eigen::VectorXd column = (gp - gm) / (2 * step);
    for (int l = 0; l < 4; ++l) {
      if (m.frame(j / 4).active[l]) EXPECT_NEAR(column[4 * (j / 4) + l], h1[j / 4](j % 4, l), 1e-5);
    }
  }
}

TEST(FrictionCone, ClosedFormDerivativesMatchTracesAndFiniteDifferences) {
  std::mt19937 rng(17);
  for (ContactModel model :
       {ContactModel::kSoftFinger, ContactModel::kHardFinger, ContactModel::kFrictionless}) {
    for (double sigma : {1.0, 1.25}) {
      Grasp g = testing::SurfaceGrasp(testing::Shape::kSphere, 3, model, 1.0, &rng);
      g.contacts[1].max_normal_force = 3.0;
      GraspModel m;
      std::string error;
      ASSERT_TRUE(GraspModel::Build(g, FrictionConvention::kPaper, &m, &error));
      SolverOptions o = testing::PaperOptions();
      o.contact_weights.resize(3);
      for (auto& w : o.contact_weights) {
        w.force = Eigen::Vector4d(1.0, 2.0, 0.5, 1.5);
        w.barrier = Eigen::Vector4d(1e-3, 2e-3, 3e-3, 4e-3);
      }
      const ConeSet cones(m, o, sigma);
      Eigen::VectorXd x = 0.15 * Eigen::VectorXd::Random(12);
      for (int i = 0; i < 3; ++i) {
        x[4 * i + 2] = 1.0 + 0.3 * i;
        for (int j = 0; j < 4; ++j)
          if (!m.frame(i).active[j]) x[4 * i + j] = 0.0;
      }
      ASSERT_TRUE(cones.StrictlyInside(x));
      Eigen::VectorXd g1, g2, g3;
      std::vector<Matrix4> h1, h2;
      const double c1 = cones.Derivatives(x, &g1, &h1);
      const double c2 = cones.DerivativesByTraces(x, &g2, &h2);
      cones.Gradient(x, &g3);
      EXPECT_NEAR(c1, c2, 1e-12 * std::abs(c1));
      EXPECT_NEAR(c1, cones.Cost(x), 1e-12 * std::abs(c1));
      EXPECT_LT((g1 - g2).norm(), 1e-10 * g1.norm());
      EXPECT_LT((g1 - g3).norm(), 1e-12 * g1.norm());
      for (int i = 0; i < 3; ++i) EXPECT_LT((h1[i] - h2[i]).norm(), 1e-9 * h1[i].norm());
      ExpectFiniteDifferences(cones, m, x, g1, h1);
    }
  }
}

// The path-following aid mu * (-log(f3^2 - |v|^2) - log(f_max - f3)): its
// closed-form derivatives against finite differences, and its value.
TEST(FrictionCone, LogBarrierDerivativesMatchFiniteDifferences) {
  std::mt19937 rng(19);
  for (ContactModel model :
       {ContactModel::kSoftFinger, ContactModel::kHardFinger, ContactModel::kFrictionless}) {
    Grasp g = testing::SurfaceGrasp(testing::Shape::kBox, 3, model, 1.0, &rng);
    g.contacts[2].max_normal_force = 2.5;
    GraspModel m;
    std::string error;
    ASSERT_TRUE(GraspModel::Build(g, FrictionConvention::kCoulomb, &m, &error));
    ConeSet cones(m, testing::PaperOptions(), 1.1);
    Eigen::VectorXd x = 0.2 * Eigen::VectorXd::Random(12);
    for (int i = 0; i < 3; ++i) {
      x[4 * i + 2] = 1.0 + 0.4 * i;
      for (int j = 0; j < 4; ++j)
        if (!m.frame(i).active[j]) x[4 * i + j] = 0.0;
    }
    ASSERT_TRUE(cones.StrictlyInside(x));
    const double psi = cones.Cost(x);
    cones.set_log_barrier(0.7);
    double logs = 0.0;
    for (int i = 0; i < 3; ++i) {
      const double* f = x.data() + 4 * i;
      const double e = cones.Eigenvalue(i, f);
      const double plus = 2.0 * f[2] - e;  // f3 + sigma |v|
      logs -= std::log(e * plus);
      if (i == 2) logs -= std::log(2.5 - f[2]);
    }
    EXPECT_NEAR(cones.Cost(x), psi + 0.7 * logs, 1e-12 * std::abs(psi));
    EXPECT_EQ(cones.LogBarrierDegree(), 7.0);
    Eigen::VectorXd g1, g3;
    std::vector<Matrix4> h1;
    EXPECT_NEAR(cones.Derivatives(x, &g1, &h1), cones.Cost(x), 1e-12 * std::abs(psi));
    cones.Gradient(x, &g3);
    EXPECT_LT((g1 - g3).norm(), 1e-12 * g1.norm());
    ExpectFiniteDifferences(cones, m, x, g1, h1);
  }
}

// MinMargin is min_i rho_i, and NaN where any contact's margin is NaN (a
// force with a NaN slot), so that no "above the floor" test passes it.
TEST(MinMargin, IsTheSmallestMarginAndNaNWhereAnyIsNaN) {
  GraspModel m;
  std::string error;
  ASSERT_TRUE(GraspModel::Build(testing::PaperGrasp(), FrictionConvention::kPaper, &m, &error));
  Eigen::VectorXd f(16);
  for (int i = 0; i < 4; ++i) f.segment<4>(4 * i) << 0.1 * i, -0.05, 1.0 + i, 0.01;
  EXPECT_EQ(MinMargin(m, f), Margins(m, f).minCoeff());
  for (int i = 0; i < 4; ++i) {
    Eigen::VectorXd g = f;
    g[4 * i] = std::numeric_limits<double>::quiet_NaN();
    EXPECT_TRUE(std::isnan(MinMargin(m, g))) << "contact " << i;
    EXPECT_FALSE(MinMargin(m, g) > -1.0) << "contact " << i;
  }
}

}  // namespace
}  // namespace grasp::internal
