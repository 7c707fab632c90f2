// How many random grasps' qualities are certified (a dual proof stands
// behind quality + 1e-4), to compare builds: count random grasps (spheres,
// boxes and cylinders in turn; 3..11 soft or hard fingers; the default
// options with report_quality) from one seed. With a third argument, one
// line per grasp: index, quality (17 digits), certified (0 / 1).
//
//   build/tests/bench/certified_qualities [count seed [list]]   (6000 11)
#include <cstdio>
#include <cstdlib>
#include <random>

#include "grasp/core/solver.h"
#include "support/grasps.h"

int main(int argc, char** argv) {
  const int count = argc > 1 ? std::atoi(argv[1]) : 6000;
  const unsigned seed = argc > 2 ? static_cast<unsigned>(std::atoi(argv[2])) : 11u;
  const bool list = argc > 3;
  std::mt19937 rng(seed);
  int certified = 0, qualities = 0;
  for (int i = 0; i < count; ++i) {
    const auto [g, w] = grasp::testing::SoftAndHardCase(i, 3 + i % 9, &rng);
    grasp::SolverOptions o;
    o.report_quality = true;
    const grasp::SolveSummary s = grasp::Solve(g, w, o);
    if (!s.max_margin) continue;
    ++qualities;
    if (s.max_margin_certified) ++certified;
    if (list) std::printf("%d %.17g %d\n", i, *s.max_margin, s.max_margin_certified ? 1 : 0);
  }
  std::fprintf(stderr, "seed %u: %d of %d qualities certified\n", seed, certified, qualities);
}
