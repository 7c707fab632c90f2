// Random grasps: spheres, boxes, cylinders; 3 to 64 contacts; all models;
// wrenches in and out of range. Every answer is checked by its invariants.
#include <gtest/gtest.h>

#include "grasp/core/grasp_model.h"
#include "grasp/core/solver.h"
#include "support/dense_flow.h"
#include "support/grasps.h"

namespace grasp {
namespace {

struct Tally {
  int optimal = 0, unreachable = 0, infeasible = 0, max_margin = 0;
};

void CheckOptimal(const Grasp& g, const Wrench& w, const SolveSummary& s) {
  GraspModel m;
  std::string error;
  ASSERT_TRUE(GraspModel::Build(g, FrictionConvention::kPaper, &m, &error));
  const Eigen::VectorXd f = Eigen::Map<const Eigen::VectorXd>(s.forces.data(), s.forces.size());
  const double scale = std::max(1.0, w.AsVector().norm());
  EXPECT_LE(s.equilibrium_residual, 1e-9 * scale * std::max(1.0, f.norm()));
  EXPECT_GT(s.min_margin, 0.0);
  EXPECT_GT(s.forces.col(2).minCoeff(), 0.0);
  for (int i = 0; i < m.contact_count(); ++i) {
    for (int j = 0; j < 4; ++j) {
      if (!m.frame(i).active[j])
        EXPECT_EQ(s.forces(i, j), 0.0)
            << ContactModelName(m.frame(i).model) << " " << InitializerName(s.initial.initializer);
    }
  }
  const testing::DenseGradientFlow dense(m, 1.0, 1e-3,
                                         testing::DenseGradientFlow::Projector::kNone);
  // Projected gradient, relative to the size of the balancing terms. The
  // dense P^-1 W_i P^-1 carries a relative error ~ eps / rho^2 near a cone's
  // edge, which bounds what the reference can confirm.
  const Eigen::VectorXd grad = dense.ForceGradient(f);
  const double resolvable = std::max(1e-8, 100.0 * 2.2e-16 / (s.min_margin * s.min_margin));
  EXPECT_LT(m.ProjectToNullSpace(grad).norm(), resolvable * dense.ForceGradientScale(f))
      << StatusName(s.status) << " decrement " << s.newton_decrement << " k " << g.contacts.size()
      << " " << ContactModelName(g.contacts[0].model) << " margin " << s.min_margin
      << " iterations " << s.iterations << " cost " << s.cost;
}

TEST(RandomGrasps, EveryOutcomeIsValidOrExplained) {
  std::mt19937 rng(2024);
  Tally t;
  const ContactModel models[] = {ContactModel::kSoftFinger, ContactModel::kHardFinger,
                                 ContactModel::kFrictionless};
  for (int k : {3, 4, 6, 8, 16, 32, 64}) {
    for (int shape = 0; shape < 3; ++shape) {
      for (ContactModel model : models) {
        for (int rep = 0; rep < 3; ++rep) {
          const Grasp g =
              testing::SurfaceGrasp(static_cast<testing::Shape>(shape), k, model, 0.1, &rng);
          const Wrench w = testing::RandomWrench(2.0, 0.05, &rng);
          SolverOptions o = testing::PaperOptions();
          o.initial_margin = 0.1 * rep;
          o.margin_floor = 0.0;  // the plain optimum: CheckOptimal's condition
          const SolveSummary s = Solve(g, w, o);
          switch (s.status) {
            case Status::kOptimal:
              ++t.optimal;
              if (s.initial.initializer == Initializer::kMaxMargin) ++t.max_margin;
              CheckOptimal(g, w, s);
              break;
            case Status::kMarginUnreachable:
              ++t.unreachable;
              EXPECT_FALSE(s.message.empty());
              break;
            case Status::kInfeasibleWrench:
              ++t.infeasible;
              EXPECT_NE(s.message.find("rank"), std::string::npos);
              break;
            default:
              ADD_FAILURE() << StatusName(s.status) << ": " << s.message << " (k=" << k
                            << ", model " << ContactModelName(model) << ")";
          }
        }
      }
    }
  }
  std::cout << "optimal " << t.optimal << " (max-margin start " << t.max_margin << "), unreachable "
            << t.unreachable << ", infeasible " << t.infeasible << "\n";
  EXPECT_GT(t.optimal, 60);
  EXPECT_GT(t.max_margin, 0);
  EXPECT_GT(t.unreachable, 0);
  EXPECT_GT(t.infeasible, 0);
}

// A wrench outside the range of a rank-deficient G.
TEST(RandomGrasps, WrenchOutsideTheRange) {
  Grasp g;
  for (int i = 0; i < 4; ++i) {
    Contact c;
    c.position = Eigen::Vector3d(i, 0, 0);
    c.normal = {0, 0, 1};
    c.model = ContactModel::kFrictionless;
    g.contacts.push_back(c);
  }
  Wrench w;
  w.force = {1, 0, 0};
  const SolveSummary s = Solve(g, w, SolverOptions());
  EXPECT_EQ(s.status, Status::kInfeasibleWrench);
  EXPECT_NE(s.message.find("not in the range of G"), std::string::npos) << s.message;
  EXPECT_FALSE(s.max_margin.has_value());
  // With the quality asked for it ranks with the rest: -1 (no force balances
  // this wrench at all), certified.
  SolverOptions ranked;
  ranked.report_quality = true;
  const SolveSummary q = Solve(g, w, ranked);
  EXPECT_EQ(q.status, Status::kInfeasibleWrench);
  ASSERT_TRUE(q.max_margin.has_value());
  EXPECT_EQ(*q.max_margin, -1.0);
  EXPECT_TRUE(q.max_margin_certified);
  // A wrench in the range of a rank-deficient G is refused all the same;
  // -1 is then only a lower bound.
  w.force = {0, 0, -1};
  const SolveSummary in_range = Solve(g, w, ranked);
  EXPECT_EQ(in_range.status, Status::kInfeasibleWrench);
  ASSERT_TRUE(in_range.max_margin.has_value());
  EXPECT_EQ(*in_range.max_margin, -1.0);
  EXPECT_FALSE(in_range.max_margin_certified);
}

}  // namespace
}  // namespace grasp
