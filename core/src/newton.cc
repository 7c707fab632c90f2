// Feasible damped Newton for psi on {G f = -f_e}: the block-diagonal Hessian
// and G's 6 rows are eliminated through a 6x6 system (block_kkt.h), the step
// is cut to stay strictly inside the (tightened) cones, and the method stops
// on the Newton-decrement certificate.
#include <cmath>
#include <limits>

#include "block_kkt.h"
#include "optimizer.h"

namespace grasp::internal {
namespace {

// One Newton system: psi's derivatives at x and the step on G f = -f_e. The
// workspace is reused across iterations.
struct NewtonWorkspace {
  Eigen::MatrixXd rows;
  std::vector<Eigen::Matrix4d> blocks;
  BlockKktSolver solver;
  bool damped = false;  // the last system needed damping
};

// One per thread, reused by every solve on it: a solver's buffers keep
// their size from one solve to the next, so repeated solves of a grasp
// allocate nothing here (and never make glibc trim and regrow its heap).
NewtonWorkspace& ThreadWorkspace() {
  thread_local NewtonWorkspace workspace;
  return workspace;
}

bool NewtonStep(const OptimizeContext& c, NewtonWorkspace* w,
                const Eigen::VectorXd& x, double* cost,
                Eigen::VectorXd* gradient, BlockKktStep* step) {
  w->damped = false;
  *cost = c.cones->Derivatives(x, gradient, &w->blocks);
  BlockKktProblem p;
  p.blocks = &w->blocks;
  p.gradient = gradient;
  p.rows = &w->rows;
  if (w->solver.Solve(p, step)) return true;
  // A contact whose force tends to zero has a huge Hessian block and takes
  // its columns of G out of the reduced system, which then looks singular.
  // Damping every block towards its own diagonal scale restores a descent
  // step (the line search judges it; the certificate is taken only from
  // undamped systems, see RunNewton).
  for (Eigen::Matrix4d& h : w->blocks) h.diagonal() *= 1.0 + 1e-6;
  for (Eigen::Matrix4d& h : w->blocks) h += 1e-9 * h.diagonal().maxCoeff() * Eigen::Matrix4d::Identity();
  w->damped = true;
  return w->solver.Solve(p, step);
}

}  // namespace

void ProjectOntoEquilibrium(const OptimizeContext& c, Eigen::VectorXd* x);

namespace {

// The longest of a few steps along the Newton step dh taken at x that stays
// inside and lowers the Newton decrement below `decrement`.
bool DecrementStep(const OptimizeContext& c, NewtonWorkspace* w, const Eigen::VectorXd& x,
                   const Eigen::VectorXd& dh, double decrement, Eigen::VectorXd* trial,
                   double* alpha) {
  double cost;
  Eigen::VectorXd g;
  BlockKktStep trial_step;
  for (double a = 1.0; a >= 1.0 / 256; a *= 0.25) {
    *trial = x + a * dh;
    ProjectOntoEquilibrium(c, trial);
    if (!c.cones->StrictlyInside(*trial)) continue;
    if (!NewtonStep(c, w, *trial, &cost, &g, &trial_step)) continue;
    if (std::sqrt(std::max(0.0, trial_step.decrement_squared)) < decrement) {
      *alpha = a;
      return true;
    }
  }
  return false;
}

}  // namespace

void ProjectOntoEquilibrium(const OptimizeContext& c, Eigen::VectorXd* x) {
  c.model->SubtractPseudoInverse(c.model->Apply(*x) - c.rhs, x);
}

bool HasCallback(const OptimizeContext& c) {
  return c.hooks != nullptr && static_cast<bool>(c.hooks->on_iteration);
}

bool Emit(const OptimizeContext& c, Phase phase, int index,
          const Eigen::VectorXd& x, double step, bool last) {
  if (c.hooks == nullptr) return true;
  if (c.hooks->should_stop && c.hooks->should_stop()) return false;
  if (!HasCallback(c)) return true;
  const int every = std::max(1, c.hooks->trace_every);
  if (!last && index % every != 0) return true;
  IterationEvent e;
  e.phase = phase;
  e.index = index;
  e.forces = ToForceMatrix(x) * c.force_scale;
  e.margins = Margins(*c.model, x);
  e.cost = c.cones->Cost(x) * c.force_scale;
  e.step = step;
  return c.hooks->on_iteration(e);
}

bool MeetsCertificate(const OptimizeContext& c, double decrement, double cost) {
  // lambda^2 / 2 estimates psi - psi*: a relative suboptimality bound.
  return std::isfinite(decrement) &&
         0.5 * decrement * decrement <=
             c.options->tolerance * std::max(1.0, std::abs(cost));
}

double NewtonDecrement(const OptimizeContext& c, const Eigen::VectorXd& x) {
  if (!c.cones->StrictlyInside(x)) return std::numeric_limits<double>::quiet_NaN();
  NewtonWorkspace& w = ThreadWorkspace();
  w.rows = c.model->scaled_matrix();
  double cost;
  Eigen::VectorXd g;
  BlockKktStep step;
  if (!NewtonStep(c, &w, x, &cost, &g, &step)) {
    return std::numeric_limits<double>::quiet_NaN();
  }
  return std::sqrt(std::max(0.0, step.decrement_squared));
}

OptimizeResult RunNewton(const OptimizeContext& c, Eigen::VectorXd x) {
  OptimizeResult r;
  NewtonWorkspace& w = ThreadWorkspace();
  w.rows = c.model->scaled_matrix();
  const int max_iterations = c.options->ResolvedMaxIterations();
  Eigen::VectorXd g, trial;
  BlockKktStep step;
  double cost = 0.0;
  // After the certificate, up to kPolish more steps: in the quadratic region
  // each squares the error, taking the projected gradient from the tolerance
  // down to round-off.
  constexpr int kPolish = 4;
  int polished = 0;
  for (;;) {
    if (!NewtonStep(c, &w, x, &cost, &g, &step)) {
      r.message = "Newton system is singular";
      r.stalled = !r.converged;
      break;
    }
    r.decrement = std::sqrt(std::max(0.0, step.decrement_squared));
    if (!r.converged && !w.damped && MeetsCertificate(c, r.decrement, cost)) {
      r.converged = true;
    }
    if (r.converged) {
      // Polish: psi no longer resolves the decrease (it is below psi's
      // rounding), so the merit is the decrement itself: the longest step
      // that stays inside and shrinks it is kept.
      Eigen::VectorXd trial, trial_g;
      BlockKktStep trial_step;
      for (; polished < kPolish; ++polished) {
        // Nothing left to gain once psi - psi* is far below psi's rounding.
        if (r.decrement * r.decrement <= 1e-24 * std::max(1.0, std::abs(cost))) break;
        bool improved = false;
        double alpha = 1.0;
        for (int ls = 0; ls < 3 && !improved; ++ls, alpha *= 0.25) {
          trial = x + alpha * step.dh;
          ProjectOntoEquilibrium(c, &trial);
          if (!c.cones->StrictlyInside(trial)) continue;
          double trial_cost;
          if (!NewtonStep(c, &w, trial, &trial_cost, &trial_g, &trial_step)) break;
          const double trial_decrement =
              std::sqrt(std::max(0.0, trial_step.decrement_squared));
          if (!(trial_decrement < r.decrement)) continue;
          x.swap(trial);
          std::swap(step, trial_step);
          cost = trial_cost;
          r.decrement = trial_decrement;
          improved = true;
          ++r.iterations;
          if (!Emit(c, Phase::kOptimize, r.iterations, x, alpha)) {
            r.cancelled = true;
            break;
          }
        }
        if (!improved || r.cancelled) break;
      }
      break;
    }
    if (r.iterations >= max_iterations) break;

    // Largest step (halving from 1) that stays strictly inside, then Armijo.
    // Near the optimum trial points are put back onto G f = -f_e before they
    // are compared: psi's gradient is large across the equilibrium set (the
    // multipliers), so round-off off the set would swamp the decrease.
    const double slack = 1e-14 * std::max(1.0, std::abs(cost));
    double alpha = 1.0;
    bool accepted = false;
    const bool near_optimum =
        step.decrement_squared <= 1e-6 * std::max(1.0, std::abs(cost));
    for (int ls = 0; ls < 80; ++ls, alpha *= 0.5) {
      trial = x + alpha * step.dh;
      if (near_optimum) ProjectOntoEquilibrium(c, &trial);
      if (!c.cones->StrictlyInside(trial)) continue;
      const double trial_cost = c.cones->Cost(trial);
      if (trial_cost <= cost - 0.25 * alpha * step.decrement_squared + slack) {
        accepted = true;
        break;
      }
    }
    if (!accepted &&
        step.decrement_squared <= 1e-4 * std::max(1.0, std::abs(cost))) {
      // Close to a cone's edge psi's rounding (its barrier terms carry a
      // relative error ~ eps / margin^2) can exceed the decrease a step
      // makes: then the decrement itself is the merit, as in polishing. In
      // this region Newton's full steps shrink it quadratically.
      accepted = DecrementStep(c, &w, x, step.dh, r.decrement, &trial, &alpha);
    }
    if (!accepted) {
      if (!r.converged) {
        // No decrease is measurable in floating point: optimal up to
        // round-off when the decrement is that small.
        r.converged = step.decrement_squared <= 1e-12 * std::max(1.0, std::abs(cost));
        if (!r.converged) {
          r.message = "line search stalled";
          r.stalled = true;
        }
      }
      break;
    }
    if (!near_optimum && r.iterations % 4 == 3) {
      Eigen::VectorXd& corrected = g;  // reuse a buffer: g is recomputed next
      corrected = trial;
      ProjectOntoEquilibrium(c, &corrected);
      if (c.cones->StrictlyInside(corrected)) trial.swap(corrected);
    }
    x.swap(trial);
    ++r.iterations;
    if (!Emit(c, Phase::kOptimize, r.iterations, x, alpha)) {
      r.cancelled = true;
      break;
    }
  }
  // The last iterate is always traced.
  const int every = c.hooks ? std::max(1, c.hooks->trace_every) : 1;
  if (!r.cancelled && r.iterations > 0 && r.iterations % every != 0 &&
      HasCallback(c) && !Emit(c, Phase::kOptimize, r.iterations, x, 0.0, true)) {
    r.cancelled = true;
  }
  r.x = std::move(x);
  return r;
}

}  // namespace grasp::internal
