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
  const grasp::ContactModel models[] = {grasp::ContactModel::kSoftFinger,
                                        grasp::ContactModel::kHardFinger};
  int certified = 0, qualities = 0;
  for (int i = 0; i < count; ++i) {
    const grasp::Grasp g = grasp::testing::SurfaceGrasp(static_cast<grasp::testing::Shape>(i % 3),
                                                        3 + i % 9, models[i % 2], 1.0, &rng);
    const grasp::Wrench w = grasp::testing::RandomWrench(2.0, 0.5, &rng);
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
