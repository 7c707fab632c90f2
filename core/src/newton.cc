// Feasible damped Newton for psi on {G f = -f_e}: the block-diagonal Hessian
// and G's 6 rows are eliminated through a 6x6 system (block_kkt.h), the step
// is cut to stay strictly inside the (tightened) cones, and the method stops
// on the Newton-decrement certificate.
#include <Eigen/Cholesky>
#include <Eigen/QR>
#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>

#include "block_kkt.h"
#include "newton_workspace.h"
#include "optimizer.h"

namespace grasp::internal {
namespace {

thread_local std::unique_ptr<NewtonWorkspace> thread_workspace;

// The caller's workspace, or one per thread for callers without one.
NewtonWorkspace& WorkspaceOf(const OptimizeContext& c) {
  if (c.newton != nullptr) return *c.newton;
  if (!thread_workspace) thread_workspace = std::make_unique<NewtonWorkspace>();
  return *thread_workspace;
}

void ResetWorkspace(const OptimizeContext& c, NewtonWorkspace* w) {
  w->rows = c.model->scaled_matrix();
  w->null_basis_ready = false;
}

// The null-space method stays dense: (4k - 6)^2 per step, used only as the
// fallback below up to this size.
constexpr int kMaxNullSpaceSize = 512;

// The Newton step by the null-space method: Z spans {d : G d = 0} and
// Z^T H Z dz = -Z^T g. Where some contacts' curvature is nearly zero (forces
// far above the load, where psi is nearly linear) their columns swamp the
// eliminated 6x6 system of the O(k) method, which then loses every digit;
// the null-space system keeps them.
bool NullSpaceStep(const GraspModel& model, NewtonWorkspace* w, const Eigen::VectorXd& gradient,
                   BlockKktStep* step) {
  const int n = static_cast<int>(gradient.size());
  if (n > kMaxNullSpaceSize) return false;
  if (!w->null_basis_ready) {
    w->qr.compute(w->rows.transpose());
    const int r = static_cast<int>(w->rows.rows());
    // Q, applied to the identity in the kept buffers (as Q * I would be).
    w->full_q.setIdentity(n, n);
    w->householder_row.resize(n);
    w->qr.householderQ().applyThisOnTheLeft(w->full_q, w->householder_row,
                                            /*inputIsIdentity=*/true);
    w->null_basis = w->full_q.rightCols(n - r);
    w->null_basis_ready = true;
  }
  const Eigen::MatrixXd& z = w->null_basis;
  w->hz.resize(n, z.cols());
  for (int i = 0; i < n / 4; ++i) {
    w->hz.middleRows<4>(4 * i).noalias() = w->blocks[i] * z.middleRows<4>(4 * i);
  }
  w->reduced.noalias() = z.transpose() * w->hz;
  Eigen::LDLT<Eigen::MatrixXd>& ldlt = w->ldlt;
  ldlt.compute(w->reduced);
  if (ldlt.info() != Eigen::Success || !ldlt.isPositive()) return false;
  w->reduced_gradient.noalias() = z.transpose() * gradient;
  w->reduced_gradient = -w->reduced_gradient;
  w->reduced_step = ldlt.solve(w->reduced_gradient);
  step->dh.noalias() = z * w->reduced_step;
  // Slots a contact model lacks have G columns of zero, so Z mixes them in;
  // their exact step is 0 (zero gradient, identity Hessian).
  for (int j = 0; j < n; ++j) {
    if (!model.frame(j / 4).active[j % 4]) step->dh[j] = 0.0;
  }
  double dec = 0.0;
  for (int i = 0; i < n / 4; ++i) {
    const Eigen::Vector4d d = step->dh.segment<4>(4 * i);
    dec += d.dot(w->blocks[i] * d);
  }
  step->decrement_squared = dec;
  return step->dh.allFinite() && std::isfinite(dec);
}

// Keeps the step's slope -g . d in *w and tells whether d is a descent step
// of positive curvature (or g is zero: the optimum itself).
bool Descends(const Eigen::VectorXd& projected, NewtonWorkspace* w, const BlockKktStep* step) {
  w->slope = -projected.dot(step->dh);
  return step->decrement_squared > 0.0 ? w->slope > 0.0 : projected.isZero(0.0);
}

bool NewtonStep(const OptimizeContext& c, NewtonWorkspace* w, const Eigen::VectorXd& x,
                double* cost, Eigen::VectorXd* gradient, BlockKktStep* step) {
  w->damped = false;
  *cost = c.cones->Derivatives(x, gradient, &w->blocks);
  // The step is the same for any g - G^T lambda; the gradient's part along
  // G's rows (psi's multipliers, large near the optimum) only cancels in the
  // elimination, so the system is given the projected gradient.
  Eigen::VectorXd& projected = w->projected_gradient;
  projected = *gradient;
  c.model->ProjectToNullSpace(&projected);
  BlockKktProblem p;
  p.blocks = &w->blocks;
  p.gradient = &projected;
  p.rows = &w->rows;
  // The exact step has -g . d = d^T H d (up to g's round-off); elimination
  // that lost its digits (see NullSpaceStep) breaks it.
  const bool solved = w->solver.Solve(p, step);
  if (solved && Descends(projected, w, step) &&
      std::abs(w->slope - step->decrement_squared) <=
          1e-6 * step->decrement_squared + 1e-12 * projected.norm() * step->dh.norm()) {
    return true;
  }
  // Past here a step that lost its digits may come with d^T H d <= 0 (near
  // a cone's edge, margins ~1e-6, the blocks are indefinite to working
  // precision): no descent direction, and once read as a decrement of 0 it
  // certified a start at 1 000 times the optimum's cost as OPTIMAL. Such
  // steps are passed over.
  if (NullSpaceStep(*c.model, w, *gradient, step) && Descends(projected, w, step)) return true;
  if (w->solver.Solve(p, step) && Descends(projected, w, step)) return true;
  // A contact whose force tends to zero has a huge Hessian block and takes
  // its columns of G out of the reduced system, which then looks singular.
  // Damping every block towards its own diagonal scale restores a step (the
  // line searches judge it; no certificate, decrement comparison or
  // reported decrement is taken from a damped system: w->damped).
  for (Eigen::Matrix4d& h : w->blocks) h.diagonal() *= 1.0 + 1e-6;
  for (Eigen::Matrix4d& h : w->blocks)
    h += 1e-9 * h.diagonal().maxCoeff() * Eigen::Matrix4d::Identity();
  w->damped = true;
  if (w->solver.Solve(p, step) && Descends(projected, w, step)) return true;
  // Forces far above the load leave some blocks' curvature ~1e-20 of the
  // largest (W_i / f3^3): no block-relative damping reaches them. Damping
  // every block by a share of the largest curvature gives a step again.
  double largest = 0.0;
  for (const Eigen::Matrix4d& h : w->blocks) largest = std::max(largest, h.diagonal().maxCoeff());
  for (Eigen::Matrix4d& h : w->blocks) h += 1e-12 * largest * Eigen::Matrix4d::Identity();
  return w->solver.Solve(p, step) && Descends(projected, w, step);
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
  for (double a = 1.0; a >= 1.0 / 256; a *= 0.25) {
    *trial = x + a * dh;
    ProjectOntoEquilibrium(c, trial);
    if (!c.cones->StrictlyInside(*trial)) continue;
    if (!NewtonStep(c, w, *trial, &cost, &w->trial_gradient, &w->trial_step) || w->damped) {
      continue;
    }
    if (std::sqrt(std::max(0.0, w->trial_step.decrement_squared)) < decrement) {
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

bool Emit(const OptimizeContext& c, Phase phase, int index, const Eigen::VectorXd& x, double step,
          bool last) {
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

// The decrement a certificate rests on: the larger of the step's two
// estimates of lambda^2, d^T H d and -g . d (equal for an exact step).
double CertifyingDecrement(const NewtonWorkspace& w, const BlockKktStep& step) {
  return std::sqrt(std::max({0.0, step.decrement_squared, w.slope}));
}

bool MeetsCertificate(const OptimizeContext& c, double decrement, double cost) {
  // lambda^2 / 2 estimates psi - psi*: a relative suboptimality bound.
  return std::isfinite(decrement) &&
         0.5 * decrement * decrement <= c.options->tolerance * std::max(1.0, std::abs(cost));
}

double NewtonDecrement(const OptimizeContext& c, const Eigen::VectorXd& x) {
  if (!c.cones->StrictlyInside(x)) return std::numeric_limits<double>::quiet_NaN();
  NewtonWorkspace& w = WorkspaceOf(c);
  ResetWorkspace(c, &w);
  double cost;
  // A damped system's decrement is biased low: no certificate rests on it.
  if (!NewtonStep(c, &w, x, &cost, &w.gradient, &w.step) || w.damped) {
    return std::numeric_limits<double>::quiet_NaN();
  }
  return CertifyingDecrement(w, w.step);
}

namespace {

// Damped Newton on psi from x, for at most max_iterations steps (stalled
// after `patience` without the certificate); iterates are traced from
// first_index + 1 on. Far from psi's optimum it gives up early
// (stalled) when its steps stay short without growing, for the path
// following below. Runs on r->x in place.
void PlainNewton(const OptimizeContext& c, NewtonWorkspace& w, int max_iterations, int patience,
                 int first_index, OptimizeResult* result) {
  ResetResult(result);
  OptimizeResult& r = *result;
  Eigen::VectorXd& x = r.x;
  int tiny_steps = 0;  // consecutive short damped steps that do not grow
  double last_alpha = 1.0;
  Eigen::VectorXd& g = w.gradient;
  Eigen::VectorXd& trial = w.trial;
  BlockKktStep& step = w.step;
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
    const bool step_damped = w.damped;  // (trial steps below overwrite w.damped)
    // Both of the step's estimates of lambda^2 (equal for an exact step):
    // where elimination lost digits, the larger.
    const double certifying = CertifyingDecrement(w, step);
    if (!r.converged && !step_damped && MeetsCertificate(c, certifying, cost)) {
      r.converged = true;
    }
    if (r.converged) {
      // Polish: psi no longer resolves the decrease (it is below psi's
      // rounding), so the merit is the decrement itself: the longest step
      // that stays inside and shrinks it is kept.
      Eigen::VectorXd& trial_g = w.trial_gradient;
      BlockKktStep& trial_step = w.trial_step;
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
          if (w.damped) continue;
          const double trial_decrement = std::sqrt(std::max(0.0, trial_step.decrement_squared));
          if (!(trial_decrement < r.decrement)) continue;
          x.swap(trial);
          std::swap(step, trial_step);
          cost = trial_cost;
          r.decrement = trial_decrement;
          improved = true;
          ++r.iterations;
          if (!Emit(c, Phase::kOptimize, first_index + r.iterations, x, alpha)) {
            r.cancelled = true;
            break;
          }
        }
        if (!improved || r.cancelled) break;
      }
      break;
    }
    if (r.iterations >= max_iterations) break;
    if (r.iterations >= patience) {
      // Steady short steps along a curved sliver of the tightened cones.
      r.message = "Newton converges slowly";
      r.stalled = true;
      break;
    }

    // Largest step (halving from 1) that stays strictly inside, then Armijo.
    // Near the optimum trial points are put back onto G f = -f_e before they
    // are compared: psi's gradient is large across the equilibrium set (the
    // multipliers), so round-off off the set would swamp the decrease.
    const double slack = 1e-14 * std::max(1.0, std::abs(cost));
    double alpha = 1.0;
    bool accepted = false;
    const bool near_optimum = step.decrement_squared <= 1e-6 * std::max(1.0, std::abs(cost));
    // Far from the optimum the trial points are not projected (below), so
    // the step itself is taken back onto G d = 0: where psi is nearly flat
    // and the step long, the eliminated system leaves |G d| up to ~2e-3 |d|,
    // and within 1e-4 of the largest margin, where the tightened cones are
    // a sliver that thin, the iterates drifted off the equilibrium and then
    // out of the cones. The step was solved for the projected gradient,
    // which is orthogonal to what this removes: its slope is kept.
    if (!near_optimum) c.model->ProjectToNullSpace(&step.dh);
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
    if (!accepted && step.decrement_squared <= 1e-4 * std::max(1.0, std::abs(cost))) {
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
        r.converged =
            !step_damped && certifying * certifying <= 1e-12 * std::max(1.0, std::abs(cost));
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
    if (!Emit(c, Phase::kOptimize, first_index + r.iterations, x, alpha)) {
      r.cancelled = true;
      break;
    }
    // Damped steps that grow (x4 or so per step) are Newton's usual approach
    // from far; short steps that do not grow are the stall.
    tiny_steps = !near_optimum && alpha < 1.0 / 64 && alpha <= last_alpha ? tiny_steps + 1 : 0;
    last_alpha = alpha;
    if (tiny_steps >= 4) {
      r.message = "Newton's steps stay tiny";
      r.stalled = true;
      break;
    }
  }
}

struct PathResult {
  bool ok = false;
  bool cancelled = false;
  int iterations = 0;
};

// Path following for starts far from psi's optimum. There psi is nearly
// linear: its Hessian falls like W_i / f3^3 where forces are large, so the
// reduced Newton system is near singular and damped steps are tiny (seen on
// max-margin starts of hundreds of times the load, with a floor near the
// largest margin). psi + mu * (log barrier of the same cones) is well
// conditioned for mu of psi's size; mu is lowered tenfold per stage, a few
// Newton steps recentring each, until the log barrier moves psi by less
// than 1e-6 of itself. Plain Newton then converges from there.
PathResult FollowCentralPath(const OptimizeContext& c, NewtonWorkspace& w, Eigen::VectorXd* x,
                             int budget, int first_index) {
  PathResult p;
  ConeSet& cones = w.path_cones;
  cones = *c.cones;
  OptimizeContext path = c;
  path.cones = &cones;
  const double degree = cones.LogBarrierDegree();
  // Start where the log barrier balances psi's force term tr(W_p P) (not its
  // barrier term, huge on a cone's edge, which would send the path far out).
  double force_cost = 0.0;
  for (int i = 0; i < cones.contact_count(); ++i) {
    force_cost += cones.block(i).linear * (*x)[4 * i + kNormalSlot];
  }
  double mu = std::max(1e-3, force_cost) / degree;
  Eigen::VectorXd& g = w.gradient;
  Eigen::VectorXd& trial = w.trial;
  BlockKktStep& step = w.step;
  for (;;) {
    cones.set_log_barrier(mu);
    for (int inner = 0; inner < 20; ++inner) {
      if (p.iterations >= budget) return p;
      double cost;
      if (!NewtonStep(path, &w, *x, &cost, &g, &step)) return p;
      // Centred enough for the next stage: lambda^2 of psi / mu + log barrier below 1/4.
      if (step.decrement_squared <= 0.25 * mu) break;
      double alpha = 1.0;
      bool accepted = false;
      for (int ls = 0; ls < 60; ++ls, alpha *= 0.5) {
        trial = *x + alpha * step.dh;
        ProjectOntoEquilibrium(c, &trial);
        accepted = cones.StrictlyInside(trial) &&
                   cones.Cost(trial) <= cost - 0.25 * alpha * step.decrement_squared;
        if (accepted) break;
      }
      if (!accepted) break;
      x->swap(trial);
      ++p.iterations;
      if (!Emit(c, Phase::kOptimize, first_index + p.iterations, *x, alpha)) {
        p.cancelled = true;
        return p;
      }
    }
    cones.set_log_barrier(0.0);
    if (mu * degree <= 1e-6 * std::max(1.0, std::abs(cones.Cost(*x)))) break;
    mu *= 0.1;
  }
  p.ok = true;
  return p;
}

}  // namespace

void ResetResult(OptimizeResult* r) {
  r->iterations = 0;
  r->converged = false;
  r->cancelled = false;
  r->stalled = false;
  r->decrement = 0.0;
  r->violations.clear();
  r->message.clear();
}

void RunNewton(const OptimizeContext& c, OptimizeResult* result) {
  NewtonWorkspace& w = WorkspaceOf(c);
  ResetWorkspace(c, &w);
  const int max_iterations = c.options->ResolvedMaxIterations();
  // Newton from a good start needs well under 30 steps; more means the
  // regime the path following is for.
  constexpr int kPatience = 30;
  OptimizeResult& r = *result;
  if (c.model->internal_force_dimension() == 0) {
    // One force balances the load (as many active slots as G's rank):
    // nothing to optimise and no direction to certify against. Newton's
    // systems, all constraint, came back "singular" or with damped steps
    // that never certify (ITERATION_LIMIT at a decrement of 6e-42).
    ResetResult(&r);
    r.converged = true;
    return;
  }
  PlainNewton(c, w, max_iterations, kPatience, 0, &r);
  if (r.stalled && !r.cancelled) {
    Eigen::VectorXd& y = w.path_start;
    y = r.x;
    const PathResult path =
        FollowCentralPath(c, w, &y, max_iterations - r.iterations, r.iterations);
    if (path.cancelled) {
      r.cancelled = true;
      r.iterations += path.iterations;
      r.x.swap(y);
    } else if (path.ok) {
      const int used = r.iterations + path.iterations;
      r.x.swap(y);
      PlainNewton(c, w, max_iterations - used, max_iterations, used, &r);
      r.iterations += used;
    }
  }
  // The last iterate is always traced.
  const int every = c.hooks ? std::max(1, c.hooks->trace_every) : 1;
  if (!r.cancelled && r.iterations > 0 && r.iterations % every != 0 && HasCallback(c) &&
      !Emit(c, Phase::kOptimize, r.iterations, r.x, 0.0, true)) {
    r.cancelled = true;
  }
}

void DropThreadNewtonWorkspace() {
  (void)thread_workspace.release();  // leaked on purpose: destroying it could free twice
}

}  // namespace grasp::internal
