// Floors just below each grasp's quality: the outcomes of a solve at
// quality - gap (no report_quality), for the certified qualities in
// (gap + 1e-3, 1) of RandomCases(count, seed). A planner that asks for the
// margin it was told, less the quality's resolution, meets these solves;
// the tightened cones are then a sliver about gap wide. Prints how many
// were solved to the certificate, and each other status and message.
//
//   build/tests/bench/near_floors [count [seed [gap [list]]]]
//   (defaults 1500 23 1e-4 0; list 1 also prints each one not OPTIMAL)
#include <cstdio>
#include <cstdlib>
#include <map>
#include <string>

#include "grasp/core/solver.h"
#include "support/grasps.h"

int main(int argc, char** argv) {
  using namespace grasp;
  const int count = argc > 1 ? std::atoi(argv[1]) : 1500;
  const unsigned seed = argc > 2 ? static_cast<unsigned>(std::atoi(argv[2])) : 23u;
  const double gap = argc > 3 ? std::atof(argv[3]) : 1e-4;
  const bool list = argc > 4 && std::atoi(argv[4]) != 0;
  const std::vector<testing::Case> cases = testing::RandomCases(count, seed);
  std::map<std::string, int> outcomes;
  int floors = 0;
  for (size_t i = 0; i < cases.size(); ++i) {
    SolverOptions ranked;
    ranked.report_quality = true;
    const SolveSummary q = Solve(cases[i].grasp, cases[i].wrench, ranked);
    if (!q.max_margin || !q.max_margin_certified || !(*q.max_margin > gap + 1e-3) ||
        *q.max_margin >= 1.0) {
      continue;
    }
    SolverOptions o;
    o.margin_floor = *q.max_margin - gap;
    const SolveSummary s = Solve(cases[i].grasp, cases[i].wrench, o);
    ++floors;
    ++outcomes[std::string(StatusName(s.status)) + (s.message.empty() ? "" : ": " + s.message)];
    if (list && s.status != Status::kOptimal) {
      std::printf("[%zu] quality %.6f: %s after %d iterations, min margin %.6f: %s\n", i,
                  *q.max_margin, StatusName(s.status), s.iterations, s.min_margin,
                  s.message.c_str());
    }
  }
  std::printf("%d floors %g below certified qualities (RandomCases(%d, %u))\n", floors, gap, count,
              seed);
  for (const auto& [outcome, n] : outcomes) std::printf("%6d  %s\n", n, outcome.c_str());
  return 0;
}
