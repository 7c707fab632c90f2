// Benchmarks of the core, each for k contacts (the argument): the paper's
// case for k = 4, evenly spread soft fingers on a sphere otherwise, gravity.
// BM_NaiveFlow is the baseline: eq. (22) with an explicit dense projector.
#include <benchmark/benchmark.h>
#include <malloc.h>

#include <cstdlib>

#include "grasp/core/grasp_model.h"
#include "grasp/core/solver.h"
#include "max_margin.h"
#include "support/dense_flow.h"
#include "support/grasps.h"

namespace {

using namespace grasp;

Grasp GraspFor(int k) { return k == 4 ? testing::PaperGrasp() : testing::SphereGrasp(k); }

void RunSolve(benchmark::State& state, Method method) {
  const Grasp g = GraspFor(static_cast<int>(state.range(0)));
  const Wrench w = testing::PaperGravity();
  SolverOptions o = testing::PaperOptions();
  o.method = method;
  int iterations = 0;
  for (auto _ : state) {
    const SolveSummary s = Solve(g, w, o);
    // The paper's literal flow may end outside a cone (CONE_VIOLATED): that
    // is its answer, and its time is what is measured.
    if (!s.ok() && s.status != Status::kConeViolated) state.SkipWithError(s.message.c_str());
    iterations = s.iterations + s.initial.iterations;
    benchmark::DoNotOptimize(s.forces.data());
  }
  state.counters["iterations"] = iterations;
  state.counters["contacts"] = static_cast<double>(state.range(0));
}

void BM_Initial(benchmark::State& state) { RunSolve(state, Method::kInitialOnly); }
void BM_Flow(benchmark::State& state) { RunSolve(state, Method::kGradientFlow); }
void BM_Newton(benchmark::State& state) { RunSolve(state, Method::kNewton); }

// 300 steps of the literal dense flow from the same safe initial values.
void BM_NaiveFlow(benchmark::State& state) {
  const Grasp g = GraspFor(static_cast<int>(state.range(0)));
  GraspModel m;
  std::string error;
  GraspModel::Build(g, FrictionConvention::kPaper, &m, &error);
  SolverOptions o = testing::PaperOptions();
  o.method = Method::kInitialOnly;
  const SolveSummary init = Solve(g, testing::PaperGravity(), o);
  const Eigen::VectorXd f0 =
      Eigen::Map<const Eigen::VectorXd>(init.forces.data(), init.forces.size());
  const testing::DenseGradientFlow dense(m, 1.0, 1e-3,
                                         testing::DenseGradientFlow::Projector::kFromBasis);
  for (auto _ : state) {
    Eigen::MatrixXd p = dense.PFromForces(f0);
    for (int it = 0; it < 300; ++it) dense.Step(&p, 0.05);
    benchmark::DoNotOptimize(p.data());
  }
  state.counters["contacts"] = static_cast<double>(state.range(0));
}

// The max-margin start alone (the internal search graspd runs where the
// paper's iteration cannot reach the margin), in the paper's convention, on
// the same grasps and load as BM_Newton, with the solve's load scale.
void BM_MaxMargin(benchmark::State& state) {
  const Grasp g = GraspFor(static_cast<int>(state.range(0)));
  GraspModel m;
  std::string error;
  GraspModel::Build(g, FrictionConvention::kPaper, &m, &error);
  const Vector6d fe = testing::PaperGravity().AsVector() / 5.0;
  int steps = 0;
  for (auto _ : state) {
    const internal::MaxMarginResult r = internal::FindMaxMarginStart(m, fe, 0.1, 10000);
    if (!r.found) state.SkipWithError("no max-margin start");
    steps = r.iterations;
    benchmark::DoNotOptimize(r.forces.data());
  }
  state.counters["steps"] = steps;
  state.counters["contacts"] = static_cast<double>(state.range(0));
}

// The quality alone (MaxMargin: the largest margin, certified to 1e-4) on
// the same grasps and load as BM_Newton.
void BM_Quality(benchmark::State& state) {
  const Grasp g = GraspFor(static_cast<int>(state.range(0)));
  const SolverOptions o = testing::PaperOptions();
  double margin = 0.0;
  for (auto _ : state) {
    margin = MaxMargin(g, testing::PaperGravity(), o);
    benchmark::DoNotOptimize(margin);
  }
  state.counters["max_margin"] = margin;
  state.counters["contacts"] = static_cast<double>(state.range(0));
}

BENCHMARK(BM_Quality)->Arg(4)->Arg(16)->Arg(64)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_MaxMargin)->Arg(4)->Arg(16)->Arg(64)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_Initial)->Arg(4)->Arg(16)->Arg(64)->Arg(256)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_Newton)->Arg(4)->Arg(16)->Arg(64)->Arg(256)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_Flow)->Arg(4)->Arg(16)->Arg(64)->Arg(256)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_NaiveFlow)->Arg(4)->Arg(16)->Unit(benchmark::kMicrosecond);

}  // namespace

// glibc returns freed heap to the kernel once more than 128 KiB is free at
// the top; at k = 256 every solve then pays ~60 page faults, which on these
// virtual machines cost more than the solve. graspd raises the thresholds
// the same way (a long-running server keeps its heap). GRASPD_DEFAULT_MALLOC=1
// measures with glibc's defaults.
int main(int argc, char** argv) {
  if (std::getenv("GRASPD_DEFAULT_MALLOC") == nullptr) {
    mallopt(M_TRIM_THRESHOLD, 256 << 20);
    mallopt(M_MMAP_THRESHOLD, 64 << 20);
  }
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
