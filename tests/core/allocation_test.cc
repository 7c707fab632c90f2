// What a solve allocates. The iterations themselves allocate nothing (the
// Newton workspace and its KKT buffers are per thread and keep their size),
// so a solve's heap allocations are a fixed handful for its setup and its
// answer, whatever its number of steps (it does not yet reach zero: the
// answer's matrices, the cone set and a few margin vectors).
// malloc is counted in this binary alone (Eigen allocates through it).
#include <gtest/gtest.h>

#include <atomic>
#include <cstdlib>

#include "grasp/core/solver.h"
#include "support/grasps.h"

namespace {
std::atomic<long> g_allocations{0};
}  // namespace

extern "C" void* __libc_malloc(size_t);
extern "C" void* __libc_calloc(size_t, size_t);
extern "C" void* __libc_realloc(void*, size_t);
extern "C" void* malloc(size_t n) {
  g_allocations.fetch_add(1, std::memory_order_relaxed);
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

// Allocations of one more solve like the previous ones (warm from `warm`
// when given), and its summary.
long AllocationsOfASolve(const Grasp& g, const SolverOptions& o, const ForceMatrix* warm,
                         SolveSummary* s) {
  const Wrench w = testing::PaperGravity();
  for (int r = 0; r < 3; ++r) Solve(g, w, o, warm);  // buffers reach their size
  const long before = g_allocations.load();
  *s = Solve(g, w, o, warm);
  return g_allocations.load() - before;
}

TEST(Allocations, NewtonStepsAllocateNothing) {
  for (int k : {4, 16, 64}) {
    const Grasp g = k == 4 ? testing::PaperGrasp() : testing::SphereGrasp(k);
    // Stopped after 2 and after 6 steps: the same path but for the steps.
    SolverOptions two = testing::PaperOptions(), six = testing::PaperOptions();
    two.max_iterations = 2;
    six.max_iterations = 6;
    SolveSummary s2, s6, full, warm;
    const long a2 = AllocationsOfASolve(g, two, nullptr, &s2);
    const long a6 = AllocationsOfASolve(g, six, nullptr, &s6);
    ASSERT_EQ(s2.status, Status::kIterationLimit);
    ASSERT_EQ(s6.status, Status::kIterationLimit);
    EXPECT_EQ(a2, a6) << "k " << k << ": four more Newton steps allocated";
    const long cold = AllocationsOfASolve(g, testing::PaperOptions(), nullptr, &full);
    ASSERT_EQ(full.status, Status::kOptimal);
    // Warm from the answer to another load: Newton has steps to take.
    Wrench other = testing::PaperGravity();
    other.force *= 1.5;
    const ForceMatrix previous = Solve(g, other, testing::PaperOptions()).forces;
    const long warmed = AllocationsOfASolve(g, testing::PaperOptions(), &previous, &warm);
    ASSERT_EQ(warm.status, Status::kOptimal);
    std::cout << "k " << k << ": " << a2 << " allocations after 2 steps, " << a6
              << " after 6, " << cold << " for the whole solve (" << full.iterations
              << " steps), " << warmed << " warm (" << warm.iterations << " steps)\n";
    // The setup and the answer: a fixed handful, not a function of k.
    EXPECT_LE(cold, 40) << "k " << k;
    EXPECT_LE(warmed, 50) << "k " << k;
  }
}

}  // namespace
}  // namespace grasp
