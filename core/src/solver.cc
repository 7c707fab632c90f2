// Orchestration of a solve: validate, find a start (warm, the paper's
// iteration, or the max-margin start), optimise, summarise.
#include "grasp/core/solver.h"

#include <chrono>
#include <cmath>
#include <exception>
#include <limits>
#include <sstream>

#include "friction_cone.h"
#include "grasp/core/grasp_model.h"
#include "initial_values.h"
#include "max_margin.h"
#include "optimizer.h"

namespace grasp {

const char* MethodName(Method method) {
  switch (method) {
    case Method::kNewton: return "NEWTON";
    case Method::kGradientFlow: return "GRADIENT_FLOW";
    case Method::kInitialOnly: return "INITIAL_ONLY";
  }
  return "UNKNOWN";
}

const char* StatusName(Status status) {
  switch (status) {
    case Status::kOptimal: return "OPTIMAL";
    case Status::kIterationLimit: return "ITERATION_LIMIT";
    case Status::kInfeasibleWrench: return "INFEASIBLE_WRENCH";
    case Status::kMarginUnreachable: return "MARGIN_UNREACHABLE";
    case Status::kInvalidInput: return "INVALID_INPUT";
    case Status::kCancelled: return "CANCELLED";
  }
  return "UNKNOWN";
}

const char* InitializerName(Initializer initializer) {
  switch (initializer) {
    case Initializer::kNone: return "NONE";
    case Initializer::kPaperIteration: return "PAPER_ITERATION";
    case Initializer::kMaxMargin: return "MAX_MARGIN";
    case Initializer::kWarmStart: return "WARM_START";
  }
  return "UNKNOWN";
}

std::string SolverOptions::Validate(int contact_count) const {
  const auto bad = [](double v) { return !std::isfinite(v); };
  if (method != Method::kNewton && method != Method::kGradientFlow &&
      method != Method::kInitialOnly) {
    return "options.method is not a known method";
  }
  if (bad(initial_margin) || initial_margin < 0.0 || initial_margin >= 1.0) {
    return "options.initial_margin must be in [0, 1)";
  }
  if (bad(epsilon) || epsilon <= 1.0) return "options.epsilon must be > 1";
  if (bad(delta0) || delta0 <= 0.0) return "options.delta0 must be > 0";
  if (bad(step) || step <= 0.0) return "options.step must be > 0";
  if (max_iterations < 0 || max_iterations > 1000000) {
    return "options.max_iterations must be in [0, 1000000] (0: default)";
  }
  if (bad(force_weight) || force_weight <= 0.0) {
    return "options.force_weight must be > 0";
  }
  if (bad(barrier_weight) || barrier_weight <= 0.0) {
    return "options.barrier_weight must be > 0";
  }
  if (!contact_weights.empty()) {
    if (static_cast<int>(contact_weights.size()) != contact_count) {
      return "options.contact_weights must have one entry per contact";
    }
    for (size_t i = 0; i < contact_weights.size(); ++i) {
      const ContactWeights& w = contact_weights[i];
      if (!w.force.allFinite() || (w.force.array() <= 0.0).any() ||
          !w.barrier.allFinite() || (w.barrier.array() <= 0.0).any()) {
        std::ostringstream out;
        out << "options.contact_weights[" << i
            << "]: weights must be finite and > 0";
        return out.str();
      }
    }
  }
  if (margin_floor &&
      (bad(*margin_floor) || *margin_floor < 0.0 || *margin_floor >= 1.0)) {
    return "options.margin_floor must be in [0, 1)";
  }
  if (bad(tolerance) || tolerance <= 0.0 || tolerance >= 1.0) {
    return "options.tolerance must be in (0, 1)";
  }
  return "";
}

namespace {

using Clock = std::chrono::steady_clock;
double Seconds(Clock::time_point a, Clock::time_point b) {
  return std::chrono::duration<double>(b - a).count();
}

SolveSummary Fail(Status status, std::string message) {
  SolveSummary s;
  s.status = status;
  s.message = std::move(message);
  return s;
}

std::string Format(double v) {
  std::ostringstream out;
  out.precision(4);
  out << v;
  return out.str();
}

SolveSummary SolveImpl(const Grasp& grasp, const Wrench& wrench,
                       const SolverOptions& options,
                       const ForceMatrix* warm_start,
                       const SolveHooks& hooks) {
  const Clock::time_point t0 = Clock::now();
  const int k = static_cast<int>(grasp.contacts.size());
  if (!wrench.force.allFinite()) {
    return Fail(Status::kInvalidInput, "wrench.force is not finite");
  }
  if (!wrench.torque.allFinite()) {
    return Fail(Status::kInvalidInput, "wrench.torque is not finite");
  }
  if (std::string e = options.Validate(k); !e.empty()) {
    return Fail(Status::kInvalidInput, e);
  }
  GraspModel model;
  std::string error;
  if (!GraspModel::Build(grasp, &model, &error)) {
    return Fail(Status::kInvalidInput, error);
  }
  const Vector6d fe = wrench.AsVector();
  if (model.rank() < 6) {
    std::ostringstream out;
    out << "grasp matrix G has rank " << model.rank()
        << " < 6: the contacts cannot balance every wrench";
    const double residual = model.RangeResidual(fe);
    if (residual > 1e-9) {
      out << ", and this wrench is not in the range of G (relative residual "
          << Format(residual) << ")";
    }
    return Fail(Status::kInfeasibleWrench, out.str());
  }

  const double floor = options.margin_floor.value_or(0.0);
  const bool guarded =
      options.method == Method::kNewton || options.margin_floor.has_value();
  const internal::ConeSet cones(model, options, 1.0 / (1.0 - floor));
  internal::OptimizeContext context;
  context.model = &model;
  context.cones = &cones;
  context.rhs = -fe;
  context.options = &options;
  context.guard_cones = guarded;
  context.hooks = &hooks;

  SolveSummary s;
  s.status = Status::kOptimal;
  Eigen::VectorXd x;
  const bool optimizing = options.method != Method::kInitialOnly;

  // 1. Warm start, corrected onto the new equilibrium. A start far closer
  // to a cone's edge than the previous answer was makes Newton's first
  // steps ill-conditioned, so the corrected start must keep at least half
  // of the previous answer's clearance above the floor.
  Eigen::VectorXd rejected_warm;  // corrected but outside, or too near, a cone
  double wanted_clearance = 0.0;
  const auto clear_enough = [&](const Eigen::VectorXd& f) {
    return cones.StrictlyInside(f) &&
           internal::Margins(model, f).minCoeff() - floor >= wanted_clearance;
  };
  if (warm_start != nullptr && optimizing) {
    if (warm_start->rows() != k) {
      s.warm_start_note = "warm start has a different number of contacts";
    } else if (!warm_start->allFinite()) {
      s.warm_start_note = "warm start is not finite";
    } else {
      Eigen::VectorXd w = Eigen::Map<const Eigen::VectorXd>(warm_start->data(), 4 * k);
      for (int i = 0; i < k; ++i) {
        for (int j = 0; j < 4; ++j) {
          if (!model.frame(i).active[j]) w[4 * i + j] = 0.0;
        }
      }
      if (cones.StrictlyInside(w)) {
        wanted_clearance = 0.5 * (internal::Margins(model, w).minCoeff() - floor);
      }
      internal::ProjectOntoEquilibrium(context, &w);
      if (clear_enough(w)) {
        x = w;
        s.warm_started = true;
        s.warm_start_note = "warm start accepted";
        s.initial.initializer = Initializer::kWarmStart;
      } else {
        rejected_warm = w;
        s.warm_start_note = cones.StrictlyInside(w)
                                ? "warm start rejected: corrected forces too near a cone's edge"
                                : "warm start rejected: corrected forces leave a friction cone";
      }
    }
  }

  // 2. Safe initial values: the paper's iteration, else the max-margin start.
  if (!s.warm_started) {
    const Clock::time_point ti = Clock::now();
    internal::PaperIteration paper(model, fe, options.epsilon, options.delta0);
    double target = options.initial_margin;
    const auto usable = [&](const Eigen::VectorXd& f) {
      return !guarded || cones.StrictlyInside(f);
    };
    std::optional<int> count = paper.FirstPassing(target);
    if (!(count && usable(paper.At(*count))) && guarded &&
        target <= floor + 0.05 * (1.0 - floor)) {
      // Start strictly above the floor, as the margin guarantee requires.
      target = floor + 0.05 * (1.0 - floor);
      count = paper.FirstPassing(target);
    }
    if (count && usable(paper.At(*count))) {
      x = paper.At(*count);
      s.initial.iterations = *count;
      s.initial.initializer = Initializer::kPaperIteration;
      if (internal::HasCallback(context)) {
        for (int c = 1; c <= *count; ++c) {
          if (!internal::Emit(context, Phase::kInitial, c, paper.At(c), 0.0,
                              c == *count)) {
            return Fail(Status::kCancelled, "cancelled during the initial values");
          }
        }
      } else if (!internal::Emit(context, Phase::kInitial, *count, x, 0.0)) {
        return Fail(Status::kCancelled, "cancelled during the initial values");
      }
    } else {
      const internal::MaxMarginResult mm =
          internal::FindMaxMarginStart(model, fe, target);
      if (!mm.found || (guarded && !cones.StrictlyInside(mm.forces))) {
        std::ostringstream out;
        out << "no equilibrium force reaches the safety margin "
            << Format(target);
        if (mm.best_is_negative) {
          out << ": no force balancing the wrench lies inside every friction "
                 "cone";
        } else if (mm.best_margin > target) {
          // The search's best point keeps its margin only off the
          // equilibrium: stating that margin would contradict the verdict.
          out << ": no start with that margin balances the wrench (are the "
                 "contacts' max_normal_force limits too small for it?)";
        } else {
          out << ": the largest reachable smallest margin is "
              << Format(mm.best_margin);
        }
        if (!mm.message.empty()) out << " (" << mm.message << ")";
        SolveSummary f = Fail(Status::kMarginUnreachable, out.str());
        f.min_margin = mm.best_is_negative ? -1.0 : mm.best_margin;
        return f;
      }
      x = mm.forces;
      s.initial.iterations = mm.iterations;
      s.initial.initializer = Initializer::kMaxMargin;
      if (!internal::Emit(context, Phase::kInitial, 1, x, 0.0, /*last=*/true)) {
        return Fail(Status::kCancelled, "cancelled during the initial values");
      }
    }
    // An optimum hugs its cones' edges, so after a change of wrench the
    // corrected previous answer is often just outside. The segment from it
    // to the safe initial values lies in the equilibrium set, and near its
    // safe end inside every cone: take the point closest to the previous
    // answer that is inside with the clearance wanted.
    if (rejected_warm.size() > 0 && cones.StrictlyInside(x)) {
      for (double tau = 1.0 / 1024; tau <= 0.5; tau *= 2.0) {
        const Eigen::VectorXd blend = (1.0 - tau) * rejected_warm + tau * x;
        if (clear_enough(blend)) {
          x = blend;
          s.warm_started = true;
          s.initial.initializer = Initializer::kWarmStart;
          std::ostringstream note;
          note << "warm start moved " << tau
               << " of the way to the safe initial values to enter the cones";
          s.warm_start_note = note.str();
          break;
        }
      }
    }
    s.initial.seconds = Seconds(ti, Clock::now());
  }
  s.initial.forces = internal::ToForceMatrix(x);
  s.initial.margins = internal::Margins(model, x);
  const Clock::time_point t1 = Clock::now();
  s.setup_seconds = Seconds(t0, t1);

  // 3. Optimise.
  if (optimizing) {
    internal::OptimizeResult r = options.method == Method::kNewton
                                     ? internal::RunNewton(context, x)
                                     : internal::RunGradientFlow(context, x);
    if (r.stalled && s.warm_started) {
      // Never worse than cold: solve again from the safe initial values
      // (a stream then shows the initial phase again).
      SolveSummary cold = SolveImpl(grasp, wrench, options, nullptr, hooks);
      std::ostringstream note;
      note << "warm start abandoned (" << r.message << " after " << r.iterations
           << " Newton steps from it); solved from the safe initial values";
      cold.warm_start_note = note.str();
      cold.total_seconds = Seconds(t0, Clock::now());
      return cold;
    }
    x = r.x;
    s.iterations = r.iterations;
    s.violations = r.violations;
    s.newton_decrement = r.decrement;
    if (r.cancelled) {
      s.status = Status::kCancelled;
      s.message = "cancelled during the optimisation";
    } else if (r.converged) {
      s.status = Status::kOptimal;
    } else {
      s.status = Status::kIterationLimit;
      s.message = r.message.empty()
                      ? "stopped at max_iterations before the Newton certificate"
                      : r.message;
    }
  } else {
    s.message = "safe initial values only (no optimisation requested)";
  }
  const Clock::time_point t2 = Clock::now();
  s.optimize_seconds = Seconds(t1, t2);

  s.forces = internal::ToForceMatrix(x);
  s.margins = internal::Margins(model, x);
  s.min_margin = s.margins.minCoeff();
  s.cost = cones.Cost(x);
  s.equilibrium_residual = (model.Apply(x) + fe).norm();
  s.total_seconds = Seconds(t0, Clock::now());
  return s;
}

}  // namespace

double Cost(const Grasp& grasp, const ForceMatrix& forces,
            const SolverOptions& options) {
  GraspModel model;
  std::string error;
  const int k = static_cast<int>(grasp.contacts.size());
  if (!options.Validate(k).empty() || !GraspModel::Build(grasp, &model, &error) ||
      forces.rows() != k) {
    return std::numeric_limits<double>::quiet_NaN();
  }
  const internal::ConeSet cones(model, options,
                                1.0 / (1.0 - options.margin_floor.value_or(0.0)));
  const Eigen::VectorXd x = Eigen::Map<const Eigen::VectorXd>(forces.data(), 4 * k);
  return cones.Cost(x);
}

SolveSummary Solve(const Grasp& grasp, const Wrench& wrench,
                   const SolverOptions& options, const ForceMatrix* warm_start,
                   const IterationCallback& callback) {
  SolveHooks hooks;
  hooks.on_iteration = callback;
  return Solve(grasp, wrench, options, warm_start, hooks);
}

SolveSummary Solve(const Grasp& grasp, const Wrench& wrench,
                   const SolverOptions& options, const ForceMatrix* warm_start,
                   const SolveHooks& hooks) {
  try {
    return SolveImpl(grasp, wrench, options, warm_start, hooks);
  } catch (const std::exception& e) {
    // Allocation failure or an exception from the callback: never escapes.
    return Fail(Status::kInvalidInput, std::string("internal error: ") + e.what());
  } catch (...) {
    return Fail(Status::kInvalidInput, "internal error");
  }
}

}  // namespace grasp
