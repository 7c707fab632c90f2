// What a solve allocates. A grasp::Solver keeps its workspace (the model,
// the cones, the start's and Newton's buffers) and fills the caller's
// summary in place: once its buffers have their size, a solve allocates
// nothing, cold or warm started. The free Solve runs a Solver kept per
// thread, so it allocates only the summary it returns.
//
// Paths that still allocate, not measured here: the max-margin start (where
// the paper's iteration cannot reach the floor), tracing, error and warning
// messages, an abandoned warm start, the gradient flow; report_quality is
// bounded (ARepeatedQualityKeepsItsPhaseOneSystem).
// malloc is counted in this binary alone (Eigen allocates through it).
#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <string>
#include <thread>
#include <utility>

#include "grasp/core/solver.h"
#include "support/grasps.h"

namespace {
std::atomic<long> g_allocations{0};
// malloc fails (returns null) when the count reaches this (-1: never).
std::atomic<long> g_fail_at{-1};
}  // namespace

extern "C" void* __libc_malloc(size_t);
extern "C" void* __libc_calloc(size_t, size_t);
extern "C" void* __libc_realloc(void*, size_t);
extern "C" void* malloc(size_t n) {
  if (g_allocations.fetch_add(1, std::memory_order_relaxed) == g_fail_at.load()) return nullptr;
  return __libc_malloc(n);
}
extern "C" void* calloc(size_t a, size_t b) {
  g_allocations.fetch_add(1, std::memory_order_relaxed);
  return __libc_calloc(a, b);
}
extern "C" void* realloc(void* p, size_t n) {
  g_allocations.fetch_add(1, std::memory_order_relaxed);
  return __libc_realloc(p, n);
}

namespace grasp {
namespace {

// The previous answer to another load, as a warm start: Newton then has
// steps to take.
ForceMatrix AnswerToAnotherLoad(const Grasp& g, const SolverOptions& o) {
  Wrench other = testing::PaperGravity();
  other.force *= 1.5;
  return Solve(g, other, o).forces;
}

Grasp GraspFor(int k) { return k == 4 ? testing::PaperGrasp() : testing::SphereGrasp(k); }

// Allocations of one more free Solve like the previous ones (warm from
// `warm` when given), and its summary.
long AllocationsOfASolve(const Grasp& g, const SolverOptions& o, const ForceMatrix* warm,
                         SolveSummary* s) {
  const Wrench w = testing::PaperGravity();
  for (int r = 0; r < 3; ++r) Solve(g, w, o, warm);  // buffers reach their size
  const long before = g_allocations.load();
  *s = Solve(g, w, o, warm);
  return g_allocations.load() - before;
}

// Allocations of a Solver's fourth solve of one problem (the first three
// give its buffers their size), and its summary.
long AllocationsOfARepeatedSolve(const Grasp& g, const Wrench& w, const SolverOptions& o,
                                 const ForceMatrix* warm, SolveSummary* s) {
  Solver solver;
  for (int r = 0; r < 3; ++r) solver.Solve(g, w, o, warm, {}, s);
  const long before = g_allocations.load();
  solver.Solve(g, w, o, warm, {}, s);
  return g_allocations.load() - before;
}

// What copying the summary allocates: the storage a returned summary owns.
long AllocationsOfACopy(const SolveSummary& s) {
  const long before = g_allocations.load();
  const SolveSummary copy = s;
  const long allocations = g_allocations.load() - before;
  EXPECT_EQ(copy.forces, s.forces);
  return allocations;
}

TEST(Allocations, NewtonStepsAllocateNothing) {
  for (int k : {4, 16, 64}) {
    const Grasp g = GraspFor(k);
    // Stopped after 2 and after 6 steps: the same path but for the steps.
    SolverOptions two = testing::PaperOptions(), six = testing::PaperOptions();
    two.max_iterations = 2;
    six.max_iterations = 6;
    SolveSummary s2, s6;
    const long a2 = AllocationsOfASolve(g, two, nullptr, &s2);
    const long a6 = AllocationsOfASolve(g, six, nullptr, &s6);
    ASSERT_EQ(s2.status, Status::kIterationLimit);
    ASSERT_EQ(s6.status, Status::kIterationLimit);
    EXPECT_EQ(a2, a6) << "k " << k << ": four more Newton steps allocated";
  }
}

TEST(Allocations, TheFreeSolveAllocatesOnlyTheSummaryItReturns) {
  for (int k : {4, 16, 64}) {
    const Grasp g = GraspFor(k);
    const SolverOptions o = testing::PaperOptions();
    SolveSummary cold, warm;
    const long cold_allocations = AllocationsOfASolve(g, o, nullptr, &cold);
    ASSERT_EQ(cold.status, Status::kOptimal);
    const ForceMatrix previous = AnswerToAnotherLoad(g, o);
    const long warm_allocations = AllocationsOfASolve(g, o, &previous, &warm);
    ASSERT_EQ(warm.status, Status::kOptimal);
    ASSERT_TRUE(warm.warm_started);
    std::cout << "k " << k << ": the free Solve allocates " << cold_allocations << " cold ("
              << cold.iterations << " steps), " << warm_allocations << " warm (" << warm.iterations
              << " steps)\n";
    EXPECT_EQ(cold_allocations, AllocationsOfACopy(cold)) << "k " << k;
    EXPECT_EQ(warm_allocations, AllocationsOfACopy(warm)) << "k " << k;
  }
}

TEST(Allocations, ARepeatedSolverSolveAllocatesNothing) {
  const Wrench w = testing::PaperGravity();
  for (int k : {4, 16, 64}) {
    const Grasp g = GraspFor(k);
    // The paper's options (Newton keeps the default floor 0.1), then a
    // floor of the caller's; both start from the paper's iteration.
    SolverOptions floored = testing::PaperOptions();
    floored.margin_floor = 0.2;
    for (const SolverOptions& o : {testing::PaperOptions(), floored}) {
      const ForceMatrix previous = AnswerToAnotherLoad(g, o);
      for (const ForceMatrix* warm : {static_cast<const ForceMatrix*>(nullptr), &previous}) {
        SolveSummary s;
        const long allocations = AllocationsOfARepeatedSolve(g, w, o, warm, &s);
        const std::string what = "k " + std::to_string(k) + (warm ? " warm" : " cold") +
                                 (o.margin_floor ? ", floor 0.2" : ", default floor");
        ASSERT_EQ(s.status, Status::kOptimal) << what;
        ASSERT_EQ(s.warm_started, warm != nullptr) << what;
        ASSERT_EQ(s.initial.initializer,
                  warm ? Initializer::kWarmStart : Initializer::kPaperIteration)
            << what;
        EXPECT_EQ(allocations, 0) << what;
      }
    }
  }
}

// One Solver for a stream of different grasps of one size: the same answers
// as fresh solves, and no allocation once the size is known.
TEST(Allocations, ASolverAlternatingGraspsOfOneSizeAllocatesNothing) {
  const Wrench w = testing::PaperGravity();
  const SolverOptions o = testing::PaperOptions();
  const Grasp a = testing::SphereGrasp(16, 50.0), b = testing::SphereGrasp(16, 80.0);
  Solver solver;
  SolveSummary s;
  solver.Solve(a, w, o, nullptr, {}, &s);
  solver.Solve(b, w, o, nullptr, {}, &s);
  for (const Grasp* g : {&a, &b, &a}) {
    const long before = g_allocations.load();
    solver.Solve(*g, w, o, nullptr, {}, &s);
    EXPECT_EQ(g_allocations.load() - before, 0);
    const SolveSummary fresh = Solve(*g, w, o);
    ASSERT_EQ(s.status, Status::kOptimal);
    EXPECT_EQ(s.forces, fresh.forces);
    EXPECT_EQ(s.iterations, fresh.iterations);
  }
}

// report_quality still allocates (the probes' trails and forces, the
// searches' iterates), but its phase-I Newton system is kept per thread: a
// repeated quality allocates at most 65 blocks (k = 4) and 25 (k = 16),
// where each of its searches once allocated its own system (and every
// phase-I step a 2 x 2 product).
TEST(Allocations, ARepeatedQualityKeepsItsPhaseOneSystem) {
  const Wrench w = testing::PaperGravity();
  // Measured 59 and 17; 100 and 70 at the start of session 10, ~60 and ~35
  // with the phase-I system made per search. The rest is mostly the dual
  // probes' (~7 each): at k = 4 this quality takes six probes, and took four
  // (44 allocations) before the largest-margin path's 1e4x stages.
  for (const auto& [k, bound] : {std::pair{4, 65L}, std::pair{16, 25L}}) {
    const Grasp g = GraspFor(k);
    SolverOptions o = testing::PaperOptions();
    o.report_quality = true;
    SolveSummary s;
    const long allocations = AllocationsOfARepeatedSolve(g, w, o, nullptr, &s);
    ASSERT_EQ(s.status, Status::kOptimal) << "k " << k;
    ASSERT_TRUE(s.max_margin_certified) << "k " << k;
    std::printf("k %d: %ld allocations\n", k, allocations);
    EXPECT_LE(allocations, bound) << "k " << k;
  }
}

// An allocation that fails anywhere in a solve (here each one in turn of a
// solve with report_quality, after a solve of another size, so that the
// kept workspaces resize) is an INTERNAL_ERROR, and the thread solves
// again as before: a failed Eigen resize leaves its old buffer freed, so
// the workspaces kept between solves (the solver's, the thread's phase-I
// and Newton buffers) are dropped, not reused or destroyed (which would
// free twice: glibc aborts).
TEST(Allocations, AFailedAllocationLeavesTheThreadSolvingAsBefore) {
  const Wrench w = testing::PaperGravity();
  SolverOptions o = testing::PaperOptions();
  o.report_quality = true;
  const Grasp small = GraspFor(4), large = GraspFor(16);
  std::thread([&] {
    const SolveSummary reference = Solve(large, w, o);
    ASSERT_EQ(reference.status, Status::kOptimal);
    const long before = g_allocations.load();
    Solve(small, w, o);
    Solve(large, w, o);
    const long per_pair = g_allocations.load() - before;
    int failed = 0;
    for (long n = 0; n < per_pair; ++n) {
      Solve(small, w, o);  // the kept buffers take the small size
      g_fail_at = g_allocations.load() + n;
      const SolveSummary s = Solve(large, w, o);
      g_fail_at = -1;
      if (s.status == Status::kInternalError) ++failed;
      const SolveSummary again = Solve(large, w, o);
      ASSERT_EQ(again.status, Status::kOptimal) << "allocation " << n;
      ASSERT_EQ(again.forces, reference.forces) << "allocation " << n;
      ASSERT_EQ(again.max_margin, reference.max_margin) << "allocation " << n;
    }
    EXPECT_GT(failed, 10);
    // MaxMargin alone (no Solver around it) likewise.
    const double quality = MaxMargin(large, w, o);
    for (long n = 0; n < 60; ++n) {
      MaxMargin(small, w, o);
      std::string error;
      g_fail_at = g_allocations.load() + n;
      const double q = MaxMargin(large, w, o, &error);
      g_fail_at = -1;
      if (std::isnan(q)) EXPECT_EQ(error.rfind("internal error", 0), 0u) << error;
      ASSERT_EQ(MaxMargin(large, w, o), quality) << "allocation " << n;
    }
    std::printf("%ld allocations per pair of solves, %d failed solves\n", per_pair, failed);
  }).join();
}

}  // namespace
}  // namespace grasp
