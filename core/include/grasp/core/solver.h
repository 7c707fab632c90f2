// The one entry point of the core: solve a grasp for a wrench.
//
// Never throws, asserts or aborts on input: every problem comes back as a
// Status with a message.
#pragma once

#include <memory>
#include <string>

#include "grasp/core/solve_summary.h"
#include "grasp/core/solver_options.h"
#include "grasp/core/types.h"

namespace grasp {

namespace internal {
struct SolveWorkspace;
}  // namespace internal

// A solver that keeps its workspace (the grasp model, the cone set, the
// start's and Newton's buffers) from one solve to the next, in the manner
// of Ceres' Solver: repeated solves of grasps of one size, cold or warm
// started, allocate nothing after the first, and the summary is filled in
// place, reusing its vectors', matrices' and strings' storage. While the
// grasp stays the same (equal in every field), its model (G and its
// factorisation) is kept too.
//
// What still allocates: the max-margin start (taken where the paper's
// iteration cannot reach the margin floor) and report_quality's search
// (their probes and iterates; their phase-I Newton system is kept per
// thread), tracing (each IterationEvent), error and warning messages, a
// warm start that is abandoned, and the gradient flow's projector. After
// an allocation failure the solver drops its workspace and builds a new one.
//
// One solver serves one thread at a time; a callback must not start a solve
// on the solver that called it (use another, or the free Solve below).
class Solver {
 public:
  Solver();
  ~Solver();
  Solver(Solver&&) noexcept;
  Solver& operator=(Solver&&) noexcept;
  Solver(const Solver&) = delete;
  Solver& operator=(const Solver&) = delete;

  // As the free Solve below, into *summary (every field is overwritten).
  void Solve(const Grasp& grasp, const Wrench& wrench, const SolverOptions& options,
             const ForceMatrix* warm_start, const SolveHooks& hooks, SolveSummary* summary);

 private:
  std::unique_ptr<internal::SolveWorkspace> workspace_;
};

// warm_start: a previous answer (k x 4) for the same grasp, or nullptr. It is
// corrected onto the new equilibrium and used when strictly inside the
// (tightened) cones; otherwise the solve starts cold. callback: optional
// trace of every iterate of both phases.
SolveSummary Solve(const Grasp& grasp, const Wrench& wrench, const SolverOptions& options,
                   const ForceMatrix* warm_start = nullptr, const IterationCallback& callback = {});

// The same, with tracing decimation and a cancellation poll. Both solve
// with a Solver kept per thread, so only the returned summary's storage is
// allocated.
SolveSummary Solve(const Grasp& grasp, const Wrench& wrench, const SolverOptions& options,
                   const ForceMatrix* warm_start, const SolveHooks& hooks);

// The grasp's quality for a wrench: max over equilibrium forces of min_i
// rho_i, in options.friction_convention, to 1e-4 (see
// SolveSummary::max_margin). NaN with *error set on invalid input, a
// rank-deficient grasp, or an allocation failure ("internal error: ...").
double MaxMargin(const Grasp& grasp, const Wrench& wrench, const SolverOptions& options,
                 std::string* error = nullptr);

// psi = tr(W_p P + W_i P^-1) of eq. (21) at the given forces, with the weights
// (defaults resolved for this wrench) and, when set, the margin floor's
// tightening of options. NaN when the input is invalid.
double Cost(const Grasp& grasp, const Wrench& wrench, const ForceMatrix& forces,
            const SolverOptions& options);

// rho = lambda / f3 of eqs. (3)-(4) for one contact force [t, tau, n, torsion],
// with lambda = f3 - sqrt(alpha^2 (f1^2 + f2^2) + beta^2 f4^2) and alpha, beta
// as the convention reads the coefficients (Coulomb: 1/mu, 1/gamma; paper:
// sqrt(1/mu), sqrt(1/mu_t)). Frictionless: 1 whenever f3 > 0. For f3 <= 0
// the margin is negative (lambda / |f3|, or -infinity at f3 = 0), so
// "rho > 0" alone is the detector.
double SafetyMargin(ContactModel model, FrictionConvention convention, double friction,
                    double torsional_friction, const Eigen::Vector4d& force);

}  // namespace grasp
