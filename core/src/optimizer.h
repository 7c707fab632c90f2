// The two optimisers of psi(P) = tr(W_p P + W_i P^-1) s.t. G f(P) = -f_e:
// the paper's gradient flow (eq. 22) and a feasible damped Newton method.
// Both work in force space, block by block: O(k) per iteration.
#pragma once

#include <Eigen/Core>
#include <string>
#include <vector>

#include "friction_cone.h"
#include "grasp/core/grasp_model.h"
#include "grasp/core/solve_summary.h"
#include "grasp/core/solver_options.h"

namespace grasp::internal {

struct NewtonWorkspace;

struct OptimizeContext {
  const GraspModel* model = nullptr;
  const ConeSet* cones = nullptr;
  Vector6d rhs = Vector6d::Zero();  // -f_e: equilibrium is G f = rhs
  const SolverOptions* options = nullptr;
  bool guard_cones = false;  // keep every iterate strictly inside the cones
  const SolveHooks* hooks = nullptr;
  // The solve works in units of the load scale F (forces / F); traced
  // forces and costs are multiplied back by it.
  double force_scale = 1.0;
  // Newton's buffers, kept by the caller (nullptr: this thread's own).
  NewtonWorkspace* newton = nullptr;
};

struct OptimizeResult {
  Eigen::VectorXd x;
  int iterations = 0;
  bool converged = false;
  bool cancelled = false;
  // Stopped short of the certificate for numerical reasons (no step
  // decreased the cost, or a singular Newton system), not by the limit.
  bool stalled = false;
  double decrement = 0.0;  // Newton decrement at x (NaN outside the cones)
  std::vector<ContactViolation> violations;
  std::string message;
};

// Both start from result->x and leave the last iterate there; the other
// fields are reset, the vectors' and strings' storage kept. Newton allocates
// nothing once its buffers have their size (the flow allocates its
// projector and the decrement's buffers each run).
void RunNewton(const OptimizeContext& context, OptimizeResult* result);
// After an allocation failure the per-thread Newton workspace (for callers
// without one) may hold a freed buffer, as in DropThreadPhaseOneBuffers:
// dropped (leaked, not destroyed), the thread's next Newton gets a new one.
void DropThreadNewtonWorkspace();
void RunGradientFlow(const OptimizeContext& context, OptimizeResult* result);
// Clears a result for a new run, keeping x and the storage of the others.
void ResetResult(OptimizeResult* result);

// Newton decrement of psi at x on the equilibrium set; NaN outside the cones.
double NewtonDecrement(const OptimizeContext& context, const Eigen::VectorXd& x);
// True when decrement^2 / 2 <= tolerance * max(1, |psi|).
bool MeetsCertificate(const OptimizeContext& context, double decrement, double cost);

// Puts x back exactly onto G x = rhs (removes round-off drift).
void ProjectOntoEquilibrium(const OptimizeContext& context, Eigen::VectorXd* x);

bool HasCallback(const OptimizeContext& context);
// Called once per iterate: polls should_stop and, for every trace_every-th
// index (or when last is set), emits a trace event. Returns false when the
// solve must stop.
bool Emit(const OptimizeContext& context, Phase phase, int index, const Eigen::VectorXd& x,
          double step, bool last = false);

}  // namespace grasp::internal
