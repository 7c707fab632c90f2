// Newton: the exact optimum, checked by optimality conditions, against the
// flow, against an independent dense solver, and with the margin floor.
#include <gtest/gtest.h>

#include <Eigen/Cholesky>
#include <Eigen/QR>

#include "grasp/core/grasp_model.h"
#include "grasp/core/solver.h"
#include "support/dense_flow.h"
#include "support/grasps.h"

namespace grasp {
namespace {

// The paper's reading and weights, and the plain optimum of psi (no floor).
SolverOptions PlainOptimum() {
  SolverOptions o = testing::PaperOptions();
  o.margin_floor = 0.0;
  return o;
}

Eigen::VectorXd Flat(const ForceMatrix& f) {
  return Eigen::Map<const Eigen::VectorXd>(f.data(), f.size());
}

// ||(I - G^+ G) grad psi||, from the dense formulas, relative to the size of
// the two terms (W_p and P^-1 W_i P^-1) that balance at the optimum.
double ProjectedGradient(const GraspModel& m, const Eigen::VectorXd& f) {
  const testing::DenseGradientFlow dense(m, 1.0, 1e-3,
                                         testing::DenseGradientFlow::Projector::kNone);
  const Eigen::VectorXd g = dense.ForceGradient(f);
  return m.ProjectToNullSpace(g).norm() / dense.ForceGradientScale(f);
}

// An independent optimiser: dense Newton over an explicit null-space basis,
// with the Hessian by central differences of the dense gradient.
Eigen::VectorXd DenseOptimum(const GraspModel& m, Eigen::VectorXd f) {
  const testing::DenseGradientFlow dense(m, 1.0, 1e-3,
                                         testing::DenseGradientFlow::Projector::kNone);
  std::vector<int> active;
  for (int i = 0; i < m.contact_count(); ++i)
    for (int j = 0; j < 4; ++j)
      if (m.frame(i).active[j]) active.push_back(4 * i + j);
  Eigen::MatrixXd ga(6, active.size());
  for (size_t j = 0; j < active.size(); ++j) ga.col(j) = m.matrix().col(active[j]);
  Eigen::HouseholderQR<Eigen::MatrixXd> qr(ga.transpose());
  const Eigen::MatrixXd q = qr.householderQ();
  const Eigen::MatrixXd za = q.rightCols(active.size() - 6);
  Eigen::MatrixXd z = Eigen::MatrixXd::Zero(m.size(), za.cols());
  for (size_t j = 0; j < active.size(); ++j) z.row(active[j]) = za.row(j);
  const auto inside = [&](const Eigen::VectorXd& x) {
    return dense.PFromForces(x).llt().info() == Eigen::Success;
  };
  for (int it = 0; it < 100; ++it) {
    const Eigen::VectorXd g = z.transpose() * dense.ForceGradient(f);
    if (g.norm() < 1e-13) break;
    Eigen::MatrixXd h(z.cols(), z.cols());
    const double eps = 1e-6 * std::max(1.0, f.norm()) * 1e-2;
    for (int c = 0; c < z.cols(); ++c) {
      h.col(c) =
          z.transpose() *
          (dense.ForceGradient(f + eps * z.col(c)) - dense.ForceGradient(f - eps * z.col(c))) /
          (2 * eps);
    }
    h = 0.5 * (h + h.transpose()).eval();
    const Eigen::VectorXd dz = -h.ldlt().solve(g);
    double t = 1.0;
    const double c0 = dense.Cost(f);
    while (t > 1e-12 &&
           (!inside(f + t * z * dz) || dense.Cost(f + t * z * dz) > c0 + 1e-4 * t * g.dot(dz)))
      t *= 0.5;
    if (t <= 1e-12) break;
    f += t * z * dz;
  }
  return f;
}

TEST(Newton, PaperCasesReachTheCertificate) {
  GraspModel m;
  std::string error;
  ASSERT_TRUE(GraspModel::Build(testing::PaperGrasp(), FrictionConvention::kPaper, &m, &error));
  for (const Wrench& w : {testing::PaperGravity(), testing::PaperExternalWrench()}) {
    const SolveSummary s = Solve(testing::PaperGrasp(), w, PlainOptimum());
    ASSERT_EQ(s.status, Status::kOptimal) << s.message;
    EXPECT_LT(ProjectedGradient(m, Flat(s.forces)), 1e-8);
    EXPECT_LE(s.equilibrium_residual, 1e-9);
    EXPECT_GT(s.min_margin, 0.0);
    EXPECT_LT(s.iterations, 40);
  }
}

TEST(Newton, NoFlowIterateIsCheaper) {
  for (double floor : {-1.0, 0.1}) {
    SolverOptions newton = testing::PaperOptions(), flow = testing::PaperOptions();
    flow.method = Method::kGradientFlow;
    flow.initial_margin = 0.2;
    if (floor >= 0) newton.margin_floor = flow.margin_floor = floor;
    const SolveSummary best = Solve(testing::PaperGrasp(), testing::PaperGravity(), newton);
    ASSERT_EQ(best.status, Status::kOptimal);
    int feasible = 0;
    Solve(testing::PaperGrasp(), testing::PaperGravity(), flow, nullptr,
          [&](const IterationEvent& e) {
            // Only iterates inside the cones are candidates of the problem.
            if (e.margins.minCoeff() > std::max(floor, 0.0)) {
              ++feasible;
              EXPECT_LE(best.cost, e.cost + 1e-9) << e.index;
            }
            return true;
          });
    EXPECT_GT(feasible, 100);
  }
}

TEST(Newton, AgreesWithAnIndependentDenseSolver) {
  std::mt19937 rng(11);
  int compared = 0;
  for (int trial = 0; trial < 24; ++trial) {
    const ContactModel model = trial % 2 ? ContactModel::kSoftFinger : ContactModel::kHardFinger;
    const testing::Shape shape = static_cast<testing::Shape>(trial % 3);
    const Grasp g = testing::SurfaceGrasp(shape, 4 + trial % 5, model, 1.0, &rng);
    const Wrench w = testing::RandomWrench(1.0, 0.3, &rng);
    const SolveSummary s = Solve(g, w, PlainOptimum());
    if (s.status != Status::kOptimal) continue;
    GraspModel m;
    std::string error;
    ASSERT_TRUE(GraspModel::Build(g, FrictionConvention::kPaper, &m, &error));
    const Eigen::VectorXd ours = Flat(s.forces);
    const Eigen::VectorXd theirs = DenseOptimum(m, Flat(s.initial.forces));
    EXPECT_LT((ours - theirs).norm(), 1e-5 * ours.norm())
        << "trial " << trial << " init " << InitializerName(s.initial.initializer) << " sum f3 "
        << s.initial.forces.col(2).sum() << " ours " << ours.norm() << " theirs " << theirs.norm();
    EXPECT_LT(ProjectedGradient(m, ours), 1e-8)
        << "trial " << trial << " decrement " << s.newton_decrement << " min margin "
        << s.min_margin << " iterations " << s.iterations << " cost " << s.cost;
    ++compared;
  }
  EXPECT_GE(compared, 12);
}

TEST(Newton, MarginFloorHoldsAtEveryIterate) {
  for (double floor : {0.0, 0.2, 0.5}) {
    SolverOptions o = testing::PaperOptions();
    o.margin_floor = floor;
    double worst = 1.0;
    const SolveSummary s = Solve(testing::PaperGrasp(), testing::PaperExternalWrench(), o, nullptr,
                                 [&](const IterationEvent& e) {
                                   if (e.phase == Phase::kOptimize)
                                     worst = std::min(worst, e.margins.minCoeff());
                                   return true;
                                 });
    ASSERT_EQ(s.status, Status::kOptimal) << s.message;
    EXPECT_GE(worst, floor);
    EXPECT_GE(s.min_margin, floor);
  }
}

// With a 20 % floor, Newton beats the paper's printed 20 % answer on both
// counts: lower psi and a higher minimum margin (paper: 98.69 and 0.0125).
TEST(Newton, BeatsThePapersPrintedAnswerWithAFloor) {
  const Grasp g = testing::PaperGrasp();
  ForceMatrix paper(4, 4);
  paper << 1.0690, -0.9872, 2.0839, -0.0031, -0.0306, 3.7720, 7.2506, 0.0277, 0.4383, 4.1793,
      9.1604, -0.0336, -3.0074, -1.5640, 6.1661, 0.0103;
  const double paper_cost = Cost(g, testing::PaperGravity(), paper, testing::PaperOptions());
  EXPECT_NEAR(paper_cost, 98.69, 0.01);
  double paper_min = 1.0;
  for (int i = 0; i < 4; ++i) {
    paper_min =
        std::min(paper_min, SafetyMargin(ContactModel::kSoftFinger, FrictionConvention::kPaper, 0.5,
                                         0.3, paper.row(i).transpose()));
  }
  EXPECT_NEAR(paper_min, 0.0125, 5e-4);

  SolverOptions o = testing::PaperOptions();
  o.initial_margin = 0.2;
  o.margin_floor = 0.2;
  const SolveSummary s = Solve(g, testing::PaperGravity(), o);
  ASSERT_EQ(s.status, Status::kOptimal) << s.message;
  EXPECT_LT(Cost(g, testing::PaperGravity(), s.forces, testing::PaperOptions()), paper_cost);
  EXPECT_LT(s.cost, paper_cost);
  EXPECT_GT(s.min_margin, paper_min);
  EXPECT_GE(s.min_margin, 0.2 - 1e-12);
}

TEST(Newton, NormalForceLimitsAreKept) {
  SolverOptions o = testing::PaperOptions();
  Grasp g = testing::PaperGrasp();
  for (Contact& c : g.contacts) c.max_normal_force = 30.0;
  double worst = 0.0;
  const SolveSummary s =
      Solve(g, testing::PaperExternalWrench(), o, nullptr, [&](const IterationEvent& e) {
        worst = std::max(worst, e.forces.col(2).maxCoeff());
        return true;
      });
  ASSERT_EQ(s.status, Status::kOptimal) << s.message;
  EXPECT_LT(worst, 30.0);
}

}  // namespace
}  // namespace grasp
