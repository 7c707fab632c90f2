// The best margins max-margin starts state, to compare builds: for each of
// RandomCases(count, seed), FindMaxMarginStart at a target no force reaches
// (0.999), whose best margin is then the largest-margin path's end (or the
// climbs' where the path fails): the "largest smallest margin found" a
// refusal states and a default floor is halved from. It is a lower bound of
// the quality, so between builds higher is better. Prints one line per
// grasp (index, best margin to 10 digits, Newton steps), then the mean best
// and the steps in all over the grasps with a non-negative best.
//
//   build/tests/bench/start_bests [count seed]   (2000 3)
#include <cstdio>
#include <cstdlib>
#include <string>

#include "grasp/core/grasp_model.h"
#include "max_margin.h"
#include "support/grasps.h"

int main(int argc, char** argv) {
  const int count = argc > 1 ? std::atoi(argv[1]) : 2000;
  const unsigned seed = argc > 2 ? static_cast<unsigned>(std::atoi(argv[2])) : 3u;
  double sum = 0.0;
  long steps = 0;
  int counted = 0, index = 0;
  for (const grasp::testing::Case& c : grasp::testing::RandomCases(count, seed)) {
    grasp::GraspModel model;
    std::string error;
    if (grasp::GraspModel::Build(c.grasp, grasp::FrictionConvention::kCoulomb, &model, &error)) {
      grasp::Vector6d load;
      load << c.wrench.force, c.wrench.torque;
      const grasp::internal::MaxMarginResult r =
          grasp::internal::FindMaxMarginStart(model, load, 0.999, 100000);
      if (!r.best_is_negative) {
        std::printf("%d %.10f %d\n", index, r.best_margin, r.iterations);
        sum += r.best_margin;
        steps += r.iterations;
        ++counted;
      }
    }
    ++index;
  }
  std::fprintf(stderr, "%d of %d grasps with a best: mean %.6f, %ld Newton steps\n", counted,
               count, counted > 0 ? sum / counted : 0.0, steps);
}
