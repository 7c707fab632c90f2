// Prints the answers of a fixed set of solves, for comparing two builds of
// the core (tests/bench/compare_answers.py): core_benchmark's grasps (the
// paper's options, a floor of 0.2, the flow, warm starts) and 400 random
// grasps (floors 0.1, 0, 0.3, the quality on some, warm starts after each).
// Per solve two lines: "F" and the forces and cost to 17 digits, then the
// index, status, counts, initializer, warnings, violations and messages.
//
//   answer_dump > answers.txt
#include <cstdio>
#include <random>

#include "grasp/core/solver.h"
#include "support/grasps.h"

namespace {

using namespace grasp;

void Print(int index, const SolveSummary& s) {
  std::printf("F");
  for (int i = 0; i < s.forces.size(); ++i) std::printf(" %.17g", s.forces.data()[i]);
  std::printf(" C %.17g\n", s.cost);
  std::printf("%d %s it=%d init=%d/%s warm=%d w=%zu v=%zu msg=%s note=%s\n", index,
              StatusName(s.status), s.iterations, s.initial.iterations,
              InitializerName(s.initial.initializer), s.warm_started, s.warnings.size(),
              s.violations.size(), s.message.c_str(), s.warm_start_note.c_str());
}

}  // namespace

int main() {
  int index = 0;
  for (int k : {4, 16, 64, 256}) {
    const Grasp g = k == 4 ? testing::PaperGrasp() : testing::SphereGrasp(k);
    const SolverOptions o = testing::PaperOptions();
    SolverOptions floored = o, flow = o;
    floored.margin_floor = 0.2;
    flow.method = Method::kGradientFlow;
    Print(index++, Solve(g, testing::PaperGravity(), o));
    Print(index++, Solve(g, testing::PaperGravity(), floored));
    Print(index++, Solve(g, testing::PaperGravity(), flow));
    Wrench other = testing::PaperGravity();
    other.force *= 1.5;
    const ForceMatrix previous = Solve(g, other, o).forces;
    Print(index++, Solve(g, testing::PaperGravity(), o, &previous));
    Print(index++, Solve(g, testing::PaperExternalWrench(), o, &previous));
  }
  std::mt19937 rng(7);
  for (int rep = 0; rep < 400; ++rep) {
    const int k = 3 + rep % 7;
    const auto shape = static_cast<testing::Shape>(rep % 3);
    const ContactModel model = rep % 5 == 0 ? ContactModel::kHardFinger : ContactModel::kSoftFinger;
    Grasp g = testing::SurfaceGrasp(shape, k, model, 0.1, &rng);
    for (Contact& c : g.contacts) {
      c.friction = 0.5;
      c.torsional_friction = 0.01;
    }
    const Wrench w = testing::RandomWrench(2.0, 0.05, &rng);
    SolverOptions o;
    if (rep % 4 == 1) o.margin_floor = 0.0;
    if (rep % 4 == 2) o.margin_floor = 0.3;
    if (rep % 9 == 3) o.report_quality = true;
    const SolveSummary s = Solve(g, w, o);
    Print(index++, s);
    if (s.ok()) {
      Wrench more = w;
      more.force *= 1.2;
      Print(index++, Solve(g, more, o, &s.forces));
    }
  }
  return 0;
}
