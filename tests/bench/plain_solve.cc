// A plain program linking the core as a library caller would: glibc's
// allocator with its default settings (no mallopt, unlike core_benchmark),
// no benchmark framework. It solves core_benchmark's grasps (the paper's for
// k = 4, soft fingers on a sphere otherwise, gravity, the paper's options)
// in a loop and prints the median per-solve time of several rounds.
//
//   plain_solve [rounds]   (default 15 rounds of ~20 ms each per k)
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <vector>

#include "grasp/core/solver.h"
#include "support/grasps.h"

namespace {

using Clock = std::chrono::steady_clock;

grasp::Grasp GraspFor(int k) {
  return k == 4 ? grasp::testing::PaperGrasp() : grasp::testing::SphereGrasp(k);
}

// Median over `rounds` of a round's time per solve, in microseconds. A round
// is as many solves as take ~20 ms, counted once from a timed warm-up.
double MedianMicroseconds(const std::function<bool()>& solve, int rounds) {
  int per_round = 1;
  for (;;) {
    const Clock::time_point t0 = Clock::now();
    for (int i = 0; i < per_round; ++i) solve();
    const double s = std::chrono::duration<double>(Clock::now() - t0).count();
    if (s > 0.02) break;
    per_round *= 2;
  }
  std::vector<double> us;
  for (int r = 0; r < rounds; ++r) {
    const Clock::time_point t0 = Clock::now();
    for (int i = 0; i < per_round; ++i) solve();
    us.push_back(1e6 * std::chrono::duration<double>(Clock::now() - t0).count() / per_round);
  }
  std::nth_element(us.begin(), us.begin() + us.size() / 2, us.end());
  return us[us.size() / 2];
}

}  // namespace

int main(int argc, char** argv) {
  const int rounds = argc > 1 ? std::max(1, std::atoi(argv[1])) : 15;
  const grasp::Wrench w = grasp::testing::PaperGravity();
  const grasp::SolverOptions o = grasp::testing::PaperOptions();
  std::printf("%6s %14s\n", "k", "Solve() us");
  for (int k : {4, 16, 64, 256}) {
    const grasp::Grasp g = GraspFor(k);
    bool ok = true;
    const double free_us = MedianMicroseconds(
        [&] {
          const grasp::SolveSummary s = grasp::Solve(g, w, o);
          ok = ok && s.ok();
          return ok;
        },
        rounds);
    std::printf("%6d %14.2f%s\n", k, free_us, ok ? "" : "  (a solve failed)");
  }
  return 0;
}
