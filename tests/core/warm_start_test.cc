// Warm starts along a trajectory of slowly changing wrenches.
#include <gtest/gtest.h>

#include "grasp/core/solver.h"
#include "support/grasps.h"

namespace grasp {
namespace {

Wrench Along(double t) {
  Wrench w = testing::PaperExternalWrench();
  w.force += Eigen::Vector3d(0.3 * std::sin(t), 0.2 * std::cos(t), 0.5 * std::sin(2 * t));
  w.torque *= 1.0 + 0.1 * std::sin(t);
  return w;
}

TEST(WarmStart, TrajectoryNeedsFewerNewtonIterations) {
  const Grasp g = testing::PaperGrasp();
  SolverOptions o = testing::PaperOptions();
  o.initial_margin = 0.2;
  ForceMatrix previous;
  int warm_total = 0, cold_total = 0;
  for (int step = 0; step < 30; ++step) {
    const Wrench w = Along(0.05 * step);
    const SolveSummary cold = Solve(g, w, o);
    ASSERT_EQ(cold.status, Status::kOptimal);
    if (step == 0) {
      previous = cold.forces;
      continue;
    }
    const SolveSummary warm = Solve(g, w, o, &previous);
    ASSERT_EQ(warm.status, Status::kOptimal) << warm.message << " step " << step;
    EXPECT_TRUE(warm.warm_started) << warm.warm_start_note;
    EXPECT_EQ(warm.initial.initializer, Initializer::kWarmStart);
    EXPECT_LT((warm.forces - cold.forces).norm(), 1e-5 * cold.forces.norm());
    warm_total += warm.iterations;
    cold_total += cold.iterations;
    previous = warm.forces;
  }
  // Each solve also spends a couple of polishing steps, warm or cold.
  EXPECT_LT(warm_total * 10, cold_total * 7) << warm_total << " vs " << cold_total;
}

// Many trajectories (a side force turning under gravity, as graspd's
// affinity test drives them): every warm-started solve reaches the same
// optimum as a cold one. Some corrected warm starts land a hair inside a
// cone, where Newton's first step used to stall.
TEST(WarmStart, EveryWarmStartAlongManyTrajectoriesIsOptimal) {
  const Grasp g = testing::PaperGrasp();
  SolverOptions o = testing::PaperOptions();
  o.initial_margin = 0.2;
  int warm_started = 0, abandoned = 0;
  for (int id = 0; id < 45; ++id) {
    ForceMatrix previous;
    for (int step = 0; step < 6; ++step) {
      const double angle = 0.15 * step + 0.4 * id;
      Wrench w;
      w.force = {0.8 * std::cos(angle), 0.8 * std::sin(angle), -10.0};
      w.torque.setZero();
      const SolveSummary cold = Solve(g, w, o);
      ASSERT_EQ(cold.status, Status::kOptimal) << cold.message;
      if (step > 0) {
        const SolveSummary warm = Solve(g, w, o, &previous);
        ASSERT_EQ(warm.status, Status::kOptimal) << warm.message << " (id " << id << ", step "
                                                 << step << "; " << warm.warm_start_note << ")";
        EXPECT_LT((warm.forces - cold.forces).norm(), 1e-6 * cold.forces.norm());
        warm_started += warm.warm_started;
        abandoned += warm.warm_start_note.find("abandoned") != std::string::npos;
      }
      previous = cold.forces;
    }
  }
  EXPECT_GT(warm_started, 45 * 5 * 9 / 10);
  // The clearance rule keeps Newton off the cones' edges: no fallback here.
  EXPECT_EQ(abandoned, 0);
}

// A warm start a hair inside a cone (here 1e-10 of margin, on the line
// through the optimum and the safe initial values, so already balancing the
// wrench): plain Newton's steps from there are tiny, and its path following
// (or, were that to stall too, the fallback to the safe initial values)
// still reaches the cold optimum.
TEST(WarmStart, AWarmStartOnAConesEdgeStillReachesTheOptimum) {
  const Grasp g = testing::PaperGrasp();
  SolverOptions o = testing::PaperOptions();
  o.initial_margin = 0.2;
  o.margin_floor = 0.0;  // the plain optimum, on the cones' edges
  const Wrench w = testing::PaperGravity();
  const SolveSummary cold = Solve(g, w, o);
  ASSERT_EQ(cold.status, Status::kOptimal);
  const auto min_margin = [&](const ForceMatrix& f) {
    double m = 1.0;
    for (int i = 0; i < f.rows(); ++i) {
      const Contact& c = g.contacts[i];
      m = std::min(m, SafetyMargin(c.model, FrictionConvention::kPaper, c.friction,
                                   c.torsional_friction, f.row(i).transpose()));
    }
    return m;
  };
  const ForceMatrix out = cold.forces - cold.initial.forces;  // away from safety
  double inside = 0.0, outside = 1.0;
  while (min_margin(cold.forces + outside * out) > 0) outside *= 2.0;
  for (int i = 0; i < 200 && min_margin(cold.forces + outside * out) < 0; ++i) {
    const double mid = 0.5 * (inside + outside);
    (min_margin(cold.forces + mid * out) > 1e-10 ? inside : outside) = mid;
    if (min_margin(cold.forces + inside * out) < 2e-10) break;
  }
  const ForceMatrix edge = cold.forces + inside * out;
  ASSERT_GT(min_margin(edge), 0.0);
  ASSERT_LT(min_margin(edge), 1e-8);
  const SolveSummary s = Solve(g, w, o, &edge);
  ASSERT_EQ(s.status, Status::kOptimal) << s.message;
  EXPECT_LT((s.forces - cold.forces).norm(), 1e-6 * cold.forces.norm());
}

TEST(WarmStart, CorrectsOntoTheNewEquilibrium) {
  const Grasp g = testing::PaperGrasp();
  const SolveSummary first = Solve(g, testing::PaperGravity(), SolverOptions());
  ASSERT_EQ(first.status, Status::kOptimal);
  // A much larger wrench: the corrected previous answer leaves a cone.
  Wrench big = testing::PaperGravity();
  big.force *= 40.0;
  big.torque = {80.0, 0, 0};
  const SolveSummary s = Solve(g, big, SolverOptions(), &first.forces);
  EXPECT_FALSE(s.warm_started);
  EXPECT_NE(s.initial.initializer, Initializer::kWarmStart);
  EXPECT_FALSE(s.warm_start_note.empty());
  EXPECT_TRUE(s.ok()) << s.message;
}

TEST(WarmStart, RejectsAWrongShape) {
  const ForceMatrix wrong = ForceMatrix::Ones(3, 4);
  const SolveSummary s =
      Solve(testing::PaperGrasp(), testing::PaperGravity(), SolverOptions(), &wrong);
  EXPECT_EQ(s.status, Status::kOptimal);
  EXPECT_FALSE(s.warm_started);
}

TEST(WarmStart, KeepsTheMarginFloor) {
  const Grasp g = testing::PaperGrasp();
  SolverOptions plain = testing::PaperOptions();
  const SolveSummary first = Solve(g, testing::PaperGravity(), plain);
  SolverOptions floored = testing::PaperOptions();
  floored.margin_floor = 0.3;
  // The plain optimum has margins far below 0.3: not usable as it is, only
  // after moving towards the safe initial values.
  double worst = 1.0;
  const SolveSummary s =
      Solve(g, testing::PaperGravity(), floored, &first.forces, [&](const IterationEvent& e) {
        if (e.phase == Phase::kOptimize) worst = std::min(worst, e.margins.minCoeff());
        return true;
      });
  ASSERT_EQ(s.status, Status::kOptimal);
  if (s.warm_started) {
    EXPECT_NE(s.warm_start_note.find("moved"), std::string::npos) << s.warm_start_note;
    EXPECT_GE(s.initial.margins.minCoeff(), 0.3);
  }
  EXPECT_GE(worst, 0.3);
  EXPECT_GE(s.min_margin, 0.3);
}

}  // namespace
}  // namespace grasp
