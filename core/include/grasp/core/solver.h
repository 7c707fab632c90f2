// The one entry point of the core: solve a grasp for a wrench.
//
// Never throws, asserts or aborts on input: every problem comes back as a
// Status with a message.
#pragma once

#include <string>

#include "grasp/core/solve_summary.h"
#include "grasp/core/solver_options.h"
#include "grasp/core/types.h"

namespace grasp {

// warm_start: a previous answer (k x 4) for the same grasp, or nullptr. It is
// corrected onto the new equilibrium and used when strictly inside the
// (tightened) cones; otherwise the solve starts cold. callback: optional
// trace of every iterate of both phases.
SolveSummary Solve(const Grasp& grasp, const Wrench& wrench, const SolverOptions& options,
                   const ForceMatrix* warm_start = nullptr, const IterationCallback& callback = {});

// The same, with tracing decimation and a cancellation poll.
SolveSummary Solve(const Grasp& grasp, const Wrench& wrench, const SolverOptions& options,
                   const ForceMatrix* warm_start, const SolveHooks& hooks);

// The grasp's quality for a wrench: max over equilibrium forces of min_i
// rho_i, in options.friction_convention, to 1e-4 (see
// SolveSummary::max_margin). NaN with *error set on invalid input or a
// rank-deficient grasp.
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
