// Floors just below each grasp's quality: the outcomes of a solve at
// quality - gap (no report_quality), for the certified qualities in
// (gap + 1e-3, 1) of RandomCases(count, seed). A planner that asks for the
// margin it was told, less the quality's resolution, meets these solves;
// the tightened cones are then a sliver about gap wide. Prints how many
// were solved to the certificate, and each other status and message; then
// the answers' largest normal force in units of the load (F, the larger of
// |force| and |torque| / the grasp's size), at those floors and in default
// solves of the same grasps (graspd warns above 100).
//
//   build/tests/bench/near_floors [count [seed [gap [list]]]]
//   (defaults 1500 23 1e-4 0; list 1 also prints each one not OPTIMAL)
#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <string>
#include <vector>

#include "grasp/core/grasp_model.h"
#include "grasp/core/solver.h"
#include "support/grasps.h"

namespace {

using namespace grasp;

// The largest normal force of an answer over the load scale F.
double Squeeze(const testing::Case& c, const SolveSummary& s) {
  GraspModel model;
  std::string error;
  GraspModel::Build(c.grasp, FrictionConvention::kCoulomb, &model, &error);
  const double load =
      std::max(c.wrench.force.norm(), c.wrench.torque.norm() / model.length_scale());
  return s.forces.col(2).maxCoeff() / load;
}

void PrintSqueezes(const char* what, std::vector<double> r) {
  if (r.empty()) return;
  std::sort(r.begin(), r.end());
  const auto at = [&](double q) { return r[static_cast<size_t>(q * (r.size() - 1))]; };
  const long over = std::count_if(r.begin(), r.end(), [](double v) { return v > 100.0; });
  std::printf(
      "largest f3 / F, %s (%zu answers): median %.3g, p90 %.3g, p99 %.3g, max %.3g; "
      "over 100: %ld\n",
      what, r.size(), at(0.5), at(0.9), at(0.99), r.back(), over);
}

}  // namespace

int main(int argc, char** argv) {
  const int count = argc > 1 ? std::atoi(argv[1]) : 1500;
  const unsigned seed = argc > 2 ? static_cast<unsigned>(std::atoi(argv[2])) : 23u;
  const double gap = argc > 3 ? std::atof(argv[3]) : 1e-4;
  const bool list = argc > 4 && std::atoi(argv[4]) != 0;
  const std::vector<testing::Case> cases = testing::RandomCases(count, seed);
  std::map<std::string, int> outcomes;
  std::vector<double> near_squeezes, default_squeezes;
  int floors = 0;
  for (size_t i = 0; i < cases.size(); ++i) {
    const testing::Case& c = cases[i];
    SolverOptions ranked;
    ranked.report_quality = true;
    const SolveSummary q = Solve(c.grasp, c.wrench, ranked);
    if (!q.max_margin || !q.max_margin_certified || !(*q.max_margin > gap + 1e-3) ||
        *q.max_margin >= 1.0) {
      continue;
    }
    if (q.ok()) default_squeezes.push_back(Squeeze(c, q));
    SolverOptions o;
    o.margin_floor = *q.max_margin - gap;
    const SolveSummary s = Solve(c.grasp, c.wrench, o);
    ++floors;
    ++outcomes[std::string(StatusName(s.status)) + (s.message.empty() ? "" : ": " + s.message)];
    if (s.ok()) near_squeezes.push_back(Squeeze(c, s));
    if (list && s.status != Status::kOptimal) {
      std::printf("[%zu] quality %.6f: %s after %d iterations, min margin %.6f: %s\n", i,
                  *q.max_margin, StatusName(s.status), s.iterations, s.min_margin,
                  s.message.c_str());
    }
  }
  std::printf("%d floors %g below certified qualities (RandomCases(%d, %u))\n", floors, gap, count,
              seed);
  for (const auto& [outcome, n] : outcomes) std::printf("%6d  %s\n", n, outcome.c_str());
  PrintSqueezes("at those floors", near_squeezes);
  PrintSqueezes("default solves of the same grasps", default_squeezes);
  return 0;
}
