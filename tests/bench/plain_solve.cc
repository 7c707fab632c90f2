// A plain program linking the core as a library caller would: glibc's
// allocator with its default settings (no mallopt, unlike core_benchmark),
// no benchmark framework. It solves core_benchmark's grasps (the paper's for
// k = 4, soft fingers on a sphere otherwise, gravity, the paper's options)
// in a loop, through the free grasp::Solve (a new summary each time) and
// through one grasp::Solver filling one summary, and prints the median
// per-solve wall and CPU times of several rounds (in microseconds).
//
//   plain_solve [rounds]   (default 15 rounds of ~20 ms each per k)
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <ctime>
#include <functional>
#include <vector>

#include "grasp/core/solver.h"
#include "support/grasps.h"

namespace {

using Clock = std::chrono::steady_clock;

grasp::Grasp GraspFor(int k) {
  return k == 4 ? grasp::testing::PaperGrasp() : grasp::testing::SphereGrasp(k);
}

double ThreadCpuSeconds() {
  timespec t;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
  return t.tv_sec + 1e-9 * t.tv_nsec;
}

struct Times {
  double wall_us, cpu_us;  // medians per solve
};

double Median(std::vector<double> v) {
  std::nth_element(v.begin(), v.begin() + v.size() / 2, v.end());
  return v[v.size() / 2];
}

// Medians over `rounds` of a round's wall and CPU time per solve, in
// microseconds (CPU time, page faults included, is the steadier figure on a
// shared machine). A round is as many solves as take ~20 ms.
Times Measure(const std::function<void()>& solve, int rounds) {
  int per_round = 1;
  for (;;) {
    const Clock::time_point t0 = Clock::now();
    for (int i = 0; i < per_round; ++i) solve();
    const double s = std::chrono::duration<double>(Clock::now() - t0).count();
    if (s > 0.02) break;
    per_round *= 2;
  }
  std::vector<double> wall, cpu;
  for (int r = 0; r < rounds; ++r) {
    const Clock::time_point t0 = Clock::now();
    const double c0 = ThreadCpuSeconds();
    for (int i = 0; i < per_round; ++i) solve();
    cpu.push_back(1e6 * (ThreadCpuSeconds() - c0) / per_round);
    wall.push_back(1e6 * std::chrono::duration<double>(Clock::now() - t0).count() / per_round);
  }
  return {Median(wall), Median(cpu)};
}

}  // namespace

int main(int argc, char** argv) {
  const int rounds = argc > 1 ? std::max(1, std::atoi(argv[1])) : 15;
  const grasp::Wrench w = grasp::testing::PaperGravity();
  const grasp::SolverOptions o = grasp::testing::PaperOptions();
  std::printf("%5s %12s %12s %20s %20s\n", "k", "Solve() wall", "Solve() cpu",
              "Solver::Solve() wall", "Solver::Solve() cpu");
  for (int k : {4, 16, 64, 256}) {
    const grasp::Grasp g = GraspFor(k);
    bool ok = true;
    const Times free_times = Measure(
        [&] {
          const grasp::SolveSummary s = grasp::Solve(g, w, o);
          ok = ok && s.ok();
        },
        rounds);
    grasp::Solver solver;
    grasp::SolveSummary summary;
    const Times solver_times = Measure(
        [&] {
          solver.Solve(g, w, o, nullptr, {}, &summary);
          ok = ok && summary.ok();
        },
        rounds);
    std::printf("%5d %12.2f %12.2f %20.2f %20.2f%s\n", k, free_times.wall_us, free_times.cpu_us,
                solver_times.wall_us, solver_times.cpu_us, ok ? "" : "  (a solve failed)");
  }
  return 0;
}
