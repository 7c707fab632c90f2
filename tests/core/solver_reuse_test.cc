// A grasp::Solver reused across solves answers exactly as a new one: its
// workspace, and the model it keeps while the grasp stays the same, carry
// nothing of one solve into the next.
#include <gtest/gtest.h>

#include "grasp/core/solver.h"
#include "support/grasps.h"

namespace grasp {
namespace {

SolveSummary FreshSolve(const Grasp& g, const Wrench& w, const SolverOptions& o,
                        const ForceMatrix* warm = nullptr) {
  Solver solver;
  SolveSummary s;
  solver.Solve(g, w, o, warm, {}, &s);
  return s;
}

void ExpectSame(const SolveSummary& a, const SolveSummary& b, const std::string& what) {
  EXPECT_EQ(a.status, b.status) << what;
  EXPECT_EQ(a.message, b.message) << what;
  EXPECT_EQ(a.warnings, b.warnings) << what;
  EXPECT_EQ(a.forces, b.forces) << what;
  EXPECT_EQ(a.margins, b.margins) << what;
  EXPECT_EQ(a.initial.forces, b.initial.forces) << what;
  EXPECT_EQ(a.initial.initializer, b.initial.initializer) << what;
  EXPECT_EQ(a.iterations, b.iterations) << what;
  EXPECT_EQ(a.cost, b.cost) << what;
  EXPECT_EQ(a.margin_floor, b.margin_floor) << what;
  EXPECT_EQ(a.warm_start_note, b.warm_start_note) << what;
}

// Normal-force limits are scaled by each solve's load: a kept model must
// take them from the grasp again, not from the previous solve.
TEST(SolverReuse, SameGraspOtherLoadsWithNormalLimits) {
  Grasp g = testing::PaperGrasp();
  for (Contact& c : g.contacts) c.max_normal_force = 12.0;
  const SolverOptions o = testing::PaperOptions();
  Solver solver;
  SolveSummary s;
  for (double load : {1.0, 2.0, 0.5, 1.0}) {
    Wrench w = testing::PaperGravity();
    w.force *= load;
    solver.Solve(g, w, o, nullptr, {}, &s);
    ASSERT_EQ(s.status, Status::kOptimal) << "load " << load;
    ExpectSame(s, FreshSolve(g, w, o), "load " + std::to_string(load));
  }
}

// Any changed field of a contact is a new grasp; a failed solve leaves
// nothing behind either.
TEST(SolverReuse, ChangedContactsAndInvalidInput) {
  const Wrench w = testing::PaperGravity();
  const SolverOptions o = testing::PaperOptions();
  const Grasp g = testing::PaperGrasp();
  Grasp more_friction = g, moved = g, other_model = g, bad = g;
  more_friction.contacts[1].friction *= 1.5;
  moved.contacts[2].position.x() += 1.0;
  other_model.contacts[0].model = ContactModel::kHardFinger;
  bad.contacts[3].normal.setZero();
  Solver solver;
  SolveSummary s;
  int n = 0;
  const Grasp* grasps[] = {&g, &more_friction, &g, &moved, &bad, &g, &other_model, &g};
  for (const Grasp* grasp : grasps) {
    solver.Solve(*grasp, w, o, nullptr, {}, &s);
    ExpectSame(s, FreshSolve(*grasp, w, o), "solve " + std::to_string(n++));
  }
  solver.Solve(bad, w, o, nullptr, {}, &s);
  EXPECT_EQ(s.status, Status::kInvalidInput);
  EXPECT_EQ(s.forces.rows(), 0);
}

// Options, conventions and warm starts change from solve to solve.
TEST(SolverReuse, OptionsConventionsAndWarmStarts) {
  const Grasp g = testing::SphereGrasp(16);
  const Wrench w = testing::PaperGravity();
  SolverOptions paper = testing::PaperOptions(), coulomb, floored = testing::PaperOptions(),
                flow = testing::PaperOptions();
  floored.margin_floor = 0.2;
  flow.method = Method::kGradientFlow;
  Wrench other = w;
  other.force *= 1.5;
  const ForceMatrix previous = FreshSolve(g, other, paper).forces;
  Solver solver;
  SolveSummary s;
  int n = 0;
  for (const SolverOptions* o : {&paper, &coulomb, &floored, &flow, &paper}) {
    for (const ForceMatrix* warm : {static_cast<const ForceMatrix*>(nullptr), &previous}) {
      solver.Solve(g, w, *o, warm, {}, &s);
      ExpectSame(s, FreshSolve(g, w, *o, warm), "solve " + std::to_string(n++));
    }
  }
}

// A moved-from solver still solves (with a new workspace).
TEST(SolverReuse, MovedFromSolverSolves) {
  const Grasp g = testing::PaperGrasp();
  const Wrench w = testing::PaperGravity();
  const SolverOptions o = testing::PaperOptions();
  Solver a;
  SolveSummary s;
  a.Solve(g, w, o, nullptr, {}, &s);
  Solver b = std::move(a);
  a.Solve(g, w, o, nullptr, {}, &s);
  ExpectSame(s, FreshSolve(g, w, o), "moved-from");
  b.Solve(g, w, o, nullptr, {}, &s);
  ExpectSame(s, FreshSolve(g, w, o), "moved-to");
}

}  // namespace
}  // namespace grasp
