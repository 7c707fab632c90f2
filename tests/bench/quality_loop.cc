// A fixed loop for instruction counts (valgrind --tool=callgrind) and
// timings of the quality: grasp::MaxMargin, or a default grasp::Solve, on
// each of phase_ratios' 300 random grasps (the same generator and seed),
// `rounds` times. Prints a checksum and the mean time per call; rounds 0
// builds the grasps only (the loop's baseline); "dump" prints each
// quality (17 digits) to compare builds.
//
//   build/tests/bench/quality_loop [rounds [quality|solve|dump]]   (1 quality)
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <random>
#include <utility>
#include <vector>

#include "grasp/core/solver.h"
#include "support/grasps.h"

int main(int argc, char** argv) {
  const int rounds = argc > 1 ? std::atoi(argv[1]) : 1;
  const char* mode = argc > 2 ? argv[2] : "quality";
  const bool solve = std::strcmp(mode, "solve") == 0;
  const bool dump = std::strcmp(mode, "dump") == 0;
  std::mt19937 rng(5);
  std::vector<grasp::Grasp> grasps;
  std::vector<grasp::Wrench> wrenches;
  for (int i = 0; i < 300; ++i) {
    grasp::testing::Case c = grasp::testing::SoftAndHardCase(i, 3 + i % 7, &rng);
    grasps.push_back(std::move(c.grasp));
    wrenches.push_back(c.wrench);
  }
  double sum = 0.0;
  const auto t0 = std::chrono::steady_clock::now();
  for (int r = 0; r < rounds; ++r) {
    for (size_t i = 0; i < grasps.size(); ++i) {
      if (solve) {
        sum += grasp::Solve(grasps[i], wrenches[i], grasp::SolverOptions()).cost;
        continue;
      }
      const double q = grasp::MaxMargin(grasps[i], wrenches[i], grasp::SolverOptions());
      sum += q;
      if (dump) std::printf("%zu %.17g\n", i, q);
    }
  }
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  const double calls = static_cast<double>(rounds) * static_cast<double>(grasps.size());
  std::fprintf(stderr, "checksum %.17g, %.1f us per call\n", sum,
               calls > 0 ? 1e6 * seconds / calls : 0.0);
}
