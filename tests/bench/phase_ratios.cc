// Over random grasps (spheres, boxes, cylinders; soft and hard fingers; the
// default options: Coulomb, the default floor), in each solve's own
// timings: the max-margin start's time against the Newton phase's, and a
// solve with report_quality against the same solve without, and the time
// of MaxMargin (the quality alone), also against the solve without. Prints
// medians and 90th percentiles; the ratios are the readable part on a
// shared machine.
//
//   build/tests/bench/phase_ratios [k]   (k = 0: 3..9 contacts in turn)
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <random>
#include <vector>

#include "grasp/core/solver.h"
#include "support/grasps.h"

namespace {

using grasp::Initializer;
using grasp::SolverOptions;
using grasp::SolveSummary;
using grasp::Status;

double Quantile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  return v[static_cast<size_t>(q * static_cast<double>(v.size() - 1))];
}

// Mean wall time of `repeats` solves, and the last summary.
double TimeSolves(const grasp::Grasp& g, const grasp::Wrench& w, const SolverOptions& o,
                  int repeats, SolveSummary* s) {
  const auto t0 = std::chrono::steady_clock::now();
  for (int r = 0; r < repeats; ++r) *s = grasp::Solve(g, w, o);
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() / repeats;
}

}  // namespace

int main(int argc, char** argv) {
  const int k = argc > 1 ? std::atoi(argv[1]) : 0;
  std::mt19937 rng(5);
  std::vector<double> start_ratio, quality_ratio, quality_seconds, alone_ratio;
  for (int i = 0; i < 300; ++i) {
    const auto [g, w] = grasp::testing::SoftAndHardCase(i, k > 0 ? k : 3 + i % 7, &rng);
    SolverOptions o;
    SolveSummary s;
    const double plain = TimeSolves(g, w, o, 5, &s);
    if (s.status != Status::kOptimal) continue;
    if (s.initial.initializer == Initializer::kMaxMargin) {
      start_ratio.push_back(s.initial.seconds / s.optimize_seconds);
    }
    o.report_quality = true;
    quality_ratio.push_back(TimeSolves(g, w, o, 5, &s) / plain);
    const auto t0 = std::chrono::steady_clock::now();
    for (int r = 0; r < 5; ++r) grasp::MaxMargin(g, w, SolverOptions());
    quality_seconds.push_back(
        std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count() / 5);
    alone_ratio.push_back(quality_seconds.back() / plain);
  }
  std::printf(
      "k %d: %zu max-margin starts, start / Newton phase median %.2f (p90 %.2f); "
      "%zu solves, with quality / without median %.2f (p90 %.2f); MaxMargin alone median "
      "%.0f us (p90 %.0f)\n",
      k, start_ratio.size(), Quantile(start_ratio, 0.5), Quantile(start_ratio, 0.9),
      quality_ratio.size(), Quantile(quality_ratio, 0.5), Quantile(quality_ratio, 0.9),
      1e6 * Quantile(quality_seconds, 0.5), 1e6 * Quantile(quality_seconds, 0.9));
  std::printf("MaxMargin alone / solve without quality median %.2f (p90 %.2f)\n",
              Quantile(alone_ratio, 0.5), Quantile(alone_ratio, 0.9));
}
