// The statuses of many solves, one line per grasp, to diff between two
// builds (answer_dump compares fewer solves in full). For each of
// RandomCases(1500, seed), seeds 1..4: the default solve with
// report_quality, then, where the quality q is in (2e-3, 1), floors
// 0.5 q, 0.9 q, 0.99 q, q - 1e-3 and 0. Each status is its Status number.
//
//   build/tests/bench/status_sweep > after.txt   # and the same from the other build
//   diff before.txt after.txt
#include <cstdio>
#include <vector>

#include "grasp/core/solver.h"
#include "support/grasps.h"

int main() {
  using namespace grasp;
  for (const unsigned seed : {1u, 2u, 3u, 4u}) {
    const std::vector<testing::Case> cases = testing::RandomCases(1500, seed);
    for (size_t i = 0; i < cases.size(); ++i) {
      const testing::Case& c = cases[i];
      SolverOptions ranked;
      ranked.report_quality = true;
      const SolveSummary s = Solve(c.grasp, c.wrench, ranked);
      std::printf("%u %zu default %d", seed, i, static_cast<int>(s.status));
      if (s.max_margin && *s.max_margin > 2e-3 && *s.max_margin < 1.0) {
        const double q = *s.max_margin;
        for (const double floor : {0.5 * q, 0.9 * q, 0.99 * q, q - 1e-3, 0.0}) {
          SolverOptions o;
          o.margin_floor = floor;
          std::printf(" %d", static_cast<int>(Solve(c.grasp, c.wrench, o).status));
        }
      }
      std::printf("\n");
    }
  }
  return 0;
}
