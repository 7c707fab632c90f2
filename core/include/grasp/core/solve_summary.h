// What a solve reports: an explicit status, the forces, and how it got there.
#pragma once

#include <Eigen/Core>
#include <functional>
#include <optional>
#include <string>
#include <vector>

#include "grasp/core/types.h"

namespace grasp {

enum class Status {
  kOptimal,            // Newton certificate met (or the flow's end point meets it)
  kIterationLimit,     // stopped at max_iterations; forces are valid but not optimal
  kInfeasibleWrench,   // rank(G) < 6 or f_e not in the range of G
  kMarginUnreachable,  // no equilibrium force reaches the requested margin
  kInvalidInput,       // the message names the contact and field
  kCancelled,          // the callback or should_stop asked to stop
  // The method ended with a force outside a friction cone (f3 <= 0, rho < 0,
  // or above a normal-force limit): the literal flow can. Forces and trace
  // are returned, but they are not safe to apply.
  kConeViolated,
  // The initial phase needed more than max_initial_iterations.
  kInitialLimit,
  // An exception inside the core (a bug or allocation failure), not the
  // caller's input.
  kInternalError,
};

const char* StatusName(Status status);

// Which start the optimisation used.
enum class Initializer {
  kNone,            // no start was produced (the solve failed before)
  kPaperIteration,  // eqs. (12)-(16)
  kMaxMargin,       // phase-I: internal force maximising the smallest margin
  kWarmStart,       // the caller's previous answer, corrected onto equilibrium
};

const char* InitializerName(Initializer initializer);

enum class Phase { kInitial, kOptimize };

// One iterate, for tracing (the paper's Fig. 2 and 3).
struct IterationEvent {
  Phase phase = Phase::kInitial;
  int index = 0;       // 1-based within the phase
  ForceMatrix forces;  // k x 4
  Eigen::VectorXd margins;
  double cost = 0.0;  // psi at this iterate (NaN where undefined)
  double step = 0.0;  // step length actually taken
};

// Return false to cancel the solve; it then ends with Status::kCancelled.
using IterationCallback = std::function<bool(const IterationEvent&)>;

// How a caller watches and stops a solve.
struct SolveHooks {
  // Called for every trace_every-th iterate of each phase and for the last
  // iterate of each phase.
  IterationCallback on_iteration;
  int trace_every = 1;
  // Polled once per iteration (cheap); returning true cancels the solve
  // within one iteration (deadlines, client cancellation).
  std::function<bool()> should_stop;
};

// Per contact: where the flow's detector (rho_i > 0 and f3 > 0) failed.
struct ContactViolation {
  int contact = 0;
  int first_iteration = 0;
  int last_iteration = 0;
  int count = 0;
};

struct InitialValues {
  ForceMatrix forces;
  Eigen::VectorXd margins;
  int iterations = 0;  // counted as the paper counts them
  Initializer initializer = Initializer::kNone;
  double seconds = 0.0;
};

// A contact's frame as used (object frame): the directions of f1, f2, f3.
struct FrameAxes {
  Eigen::Vector3d tangent, bitangent, normal;
};

struct SolveSummary {
  Status status = Status::kInvalidInput;
  std::string message;
  // Valid input that is probably wrong (outward normals), a default the
  // solve had to change (a lowered default margin floor), or an answer whose
  // largest normal force is over 100 times the load.
  std::vector<std::string> warnings;
  FrictionConvention friction_convention = FrictionConvention::kCoulomb;

  ForceMatrix forces;       // k x 4, each in its contact's frame
  Eigen::VectorXd margins;  // rho_i of eq. (4), in friction_convention
  // The same forces in the object frame: f1 t + f2 tau + f3 n, and the
  // torsion as a moment f4 n (k x 3 each).
  Eigen::Matrix<double, Eigen::Dynamic, 3> object_forces;
  Eigen::Matrix<double, Eigen::Dynamic, 3> object_moments;
  std::vector<FrameAxes> frames;  // one per contact
  InitialValues initial;
  // The margin floor the solve kept (nullopt: none, the unguarded flow).
  std::optional<double> margin_floor;
  // With SolverOptions::report_quality: the largest reachable smallest
  // margin for this wrench, to 1e-4 (negative: no force inside every cone;
  // -1 stands for -1 and below). Set on MARGIN_UNREACHABLE too.
  std::optional<double> max_margin;
  // max_margin is certified to 1e-4: a dual proof shows max_margin + 1e-4
  // out of reach (or max_margin is within 1e-4 of 1, which no margin
  // exceeds, or it is -1 and no force presses at every contact). False for
  // a quality that is only a force's margin (about 2.5 in 100 random
  // grasps, a third of those at -1, none of 1 000 box grasps: the probes
  // stay undecided): a lower bound, usually a few 1e-4 below the largest
  // margin, at times ~1e-3.
  bool max_margin_certified = false;

  double cost = 0.0;   // psi of the problem solved (cones tightened by the floor)
  int iterations = 0;  // optimisation iterations
  double min_margin = 0.0;
  double equilibrium_residual = 0.0;  // ||G f + f_e||
  bool warm_started = false;
  std::string warm_start_note;  // why a warm start was used or rejected
  std::vector<ContactViolation> violations;
  double newton_decrement = 0.0;  // at the answer (also computed for the flow)

  double setup_seconds = 0.0;
  double optimize_seconds = 0.0;
  double total_seconds = 0.0;

  // An answer a robot may apply: balanced and inside every cone.
  bool ok() const { return status == Status::kOptimal || status == Status::kIterationLimit; }
};

}  // namespace grasp
