// White-box: the closed-form derivatives of psi against the general trace
// formulas and against finite differences of the cost.
#include <gtest/gtest.h>

#include "friction_cone.h"
#include "grasp/core/grasp_model.h"
#include "support/grasps.h"

namespace grasp::internal {
namespace {

TEST(FrictionCone, ClosedFormDerivativesMatchTracesAndFiniteDifferences) {
  std::mt19937 rng(17);
  for (ContactModel model : {ContactModel::kSoftFinger, ContactModel::kHardFinger,
                             ContactModel::kFrictionless}) {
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
      for (int j = 0; j < 12; ++j) {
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
          if (m.frame(j / 4).active[l])
            EXPECT_NEAR(column[4 * (j / 4) + l], h1[j / 4](j % 4, l), 1e-5);
        }
      }
    }
  }
}

}  // namespace
}  // namespace grasp::internal
