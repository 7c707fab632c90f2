// Orchestration of a solve: validate, find a start (warm, the paper's
// iteration, or the max-margin start), optimise, summarise.
#include "grasp/core/solver.h"

#include <Eigen/Cholesky>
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
    case Method::kNewton:
      return "NEWTON";
    case Method::kGradientFlow:
      return "GRADIENT_FLOW";
    case Method::kInitialOnly:
      return "INITIAL_ONLY";
  }
  return "UNKNOWN";
}

const char* StatusName(Status status) {
  switch (status) {
    case Status::kOptimal:
      return "OPTIMAL";
    case Status::kIterationLimit:
      return "ITERATION_LIMIT";
    case Status::kInfeasibleWrench:
      return "INFEASIBLE_WRENCH";
    case Status::kMarginUnreachable:
      return "MARGIN_UNREACHABLE";
    case Status::kInvalidInput:
      return "INVALID_INPUT";
    case Status::kCancelled:
      return "CANCELLED";
    case Status::kConeViolated:
      return "CONE_VIOLATED";
    case Status::kInitialLimit:
      return "INITIAL_LIMIT";
    case Status::kInternalError:
      return "INTERNAL_ERROR";
  }
  return "UNKNOWN";
}

const char* InitializerName(Initializer initializer) {
  switch (initializer) {
    case Initializer::kNone:
      return "NONE";
    case Initializer::kPaperIteration:
      return "PAPER_ITERATION";
    case Initializer::kMaxMargin:
      return "MAX_MARGIN";
    case Initializer::kWarmStart:
      return "WARM_START";
  }
  return "UNKNOWN";
}

std::string SolverOptions::Validate(int contact_count) const {
  const auto bad = [](double v) { return !std::isfinite(v); };
  if (method != Method::kNewton && method != Method::kGradientFlow &&
      method != Method::kInitialOnly) {
    return "options.method is not a known method";
  }
  if (friction_convention != FrictionConvention::kCoulomb &&
      friction_convention != FrictionConvention::kPaper) {
    return "options.friction_convention is not a known convention";
  }
  if (initial_margin && (bad(*initial_margin) || *initial_margin < 0.0 || *initial_margin >= 1.0)) {
    return "options.initial_margin must be in [0, 1)";
  }
  if (bad(epsilon) || epsilon <= 1.0) return "options.epsilon must be > 1";
  if (delta0 && (bad(*delta0) || *delta0 <= 0.0)) return "options.delta0 must be > 0";
  if (step && (bad(*step) || *step <= 0.0)) return "options.step must be > 0";
  if (max_initial_iterations < 0 || max_initial_iterations > 10000000) {
    return "options.max_initial_iterations must be in [0, 10000000] (0: default)";
  }
  if (max_iterations < 0 || max_iterations > 1000000) {
    return "options.max_iterations must be in [0, 1000000] (0: default)";
  }
  if (bad(force_weight) || force_weight <= 0.0) {
    return "options.force_weight must be > 0";
  }
  if (barrier_weight && (bad(*barrier_weight) || *barrier_weight <= 0.0)) {
    return "options.barrier_weight must be > 0";
  }
  if (!contact_weights.empty()) {
    if (static_cast<int>(contact_weights.size()) != contact_count) {
      return "options.contact_weights must have one entry per contact";
    }
    for (size_t i = 0; i < contact_weights.size(); ++i) {
      const ContactWeights& w = contact_weights[i];
      if (!w.force.allFinite() || (w.force.array() <= 0.0).any() || !w.barrier.allFinite() ||
          (w.barrier.array() <= 0.0).any()) {
        std::ostringstream out;
        out << "options.contact_weights[" << i << "]: weights must be finite and > 0";
        return out.str();
      }
    }
  }
  if (margin_floor && (bad(*margin_floor) || *margin_floor < 0.0 || *margin_floor >= 1.0)) {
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

// The load scale F (see SolverOptions): forces are solved as multiples of it.
double LoadScale(const GraspModel& model, const Wrench& wrench) {
  const double f = std::max(wrench.force.norm(), wrench.torque.norm() / model.length_scale());
  return f > 0.0 && std::isfinite(f) ? f : 1.0;
}

// A validated problem in units of F, with every default resolved.
struct Problem {
  GraspModel model;
  Vector6d fe = Vector6d::Zero();  // f_e / F
  double force_scale = 1.0;        // F
  SolverOptions options;           // weights, delta0 and step in units of F
  // The floor the method keeps (nullopt: the unguarded flow) and whether the
  // caller asked for it (directly or through rho_d) or it is the default.
  std::optional<double> floor;
  bool floor_is_default = false;
  double target = 0.0;  // rho_d of the initial values
};

// Step 1: validate the input and put it in units of F.
std::optional<SolveSummary> Prepare(const Grasp& grasp, const Wrench& wrench,
                                    const SolverOptions& options, Problem* p) {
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
  std::string error;
  if (!GraspModel::Build(grasp, options.friction_convention, &p->model, &error)) {
    return Fail(Status::kInvalidInput, error);
  }
  const double scale = LoadScale(p->model, wrench);
  p->force_scale = scale;
  p->fe = wrench.AsVector() / scale;
  p->model.ScaleNormalLimits(1.0 / scale);

  SolverOptions& o = p->options;
  o = options;
  const double scale2 = scale * scale;
  o.barrier_weight =
      options.barrier_weight ? *options.barrier_weight / scale2 : kDefaultRelativeBarrierWeight;
  o.delta0 = options.delta0 ? *options.delta0 / scale : kDefaultRelativeDelta0;
  o.step = options.step ? *options.step / scale : kDefaultRelativeStep;
  for (ContactWeights& w : o.contact_weights) w.barrier /= scale2;
  p->target = options.initial_margin.value_or(0.0);
  p->floor.reset();  // a reused problem keeps only its buffers
  p->floor_is_default = false;
  if (options.margin_floor) {
    p->floor = *options.margin_floor;
  } else if (options.method == Method::kNewton) {
    p->floor = options.initial_margin.value_or(kDefaultMarginFloor);
    p->floor_is_default = !options.initial_margin.has_value();
  }
  return std::nullopt;
}

// Inward normals point into the object. The point nearest (least squares) to
// every contact's normal line is inside it for any convex-ish grasp and does
// not depend on the normals' signs; most normals pointing away from it is a
// likely sign error.
std::optional<std::string> OutwardNormalsWarning(const GraspModel& model) {
  const int k = model.contact_count();
  if (k < 2) return std::nullopt;
  Eigen::Vector3d centroid = Eigen::Vector3d::Zero();
  for (const ContactFrame& f : model.frames()) centroid += f.position;
  centroid /= k;
  // Parallel normals leave the lines' nearest point free along them: a small
  // pull towards the centroid fixes it.
  const double pull = 1e-3 * k;
  Eigen::Matrix3d a = pull * Eigen::Matrix3d::Identity();
  Eigen::Vector3d b = pull * centroid;
  for (const ContactFrame& f : model.frames()) {
    const Eigen::Matrix3d off = Eigen::Matrix3d::Identity() - f.normal * f.normal.transpose();
    a += off;
    b += off * f.position;
  }
  const Eigen::Vector3d inside = a.ldlt().solve(b);
  int outward = 0;
  std::ostringstream which;
  for (int i = 0; i < k; ++i) {
    const ContactFrame& f = model.frame(i);
    if (f.normal.dot(inside - f.position) < 0.0) which << (outward++ ? ", " : "") << i;
  }
  if (2 * outward <= k) return std::nullopt;
  std::ostringstream out;
  out << "normals of contacts " << which.str()
      << " point away from the grasp's interior (the point nearest every normal line); "
         "normals must point into the object";
  return out.str();
}

std::string RankMessage(const Problem& p) {
  std::ostringstream out;
  out << "grasp matrix G has rank " << p.model.rank()
      << " < 6: the contacts cannot balance every wrench";
  const double residual = p.model.RangeResidual(p.fe);
  if (residual > 1e-9) {
    out << ", and this wrench is not in the range of G (relative residual " << Format(residual)
        << ")";
  }
  return out.str();
}

// Everything the start and the optimisation share.
struct Run {
  const Problem* problem;
  double floor = 0.0;  // the floor in force (0 without one)
  bool guarded = false;
  std::optional<internal::ConeSet> cones;
  internal::OptimizeContext context;

  void SetFloor(double rho_min) {
    floor = rho_min;
    cones.emplace(problem->model, problem->options, 1.0 / (1.0 - rho_min));
    context.cones = &*cones;
  }
};

void InitRun(const Problem& p, const SolveHooks& hooks, Run* run) {
  run->problem = &p;
  run->guarded = p.floor.has_value();
  run->context.model = &p.model;
  run->context.rhs = -p.fe;
  run->context.options = &p.options;
  run->context.guard_cones = run->guarded;
  run->context.hooks = &hooks;
  run->context.force_scale = p.force_scale;
  run->SetFloor(p.floor.value_or(0.0));
}

bool ClearEnough(const Run& run, const Eigen::VectorXd& f, double clearance) {
  return run.cones->StrictlyInside(f) &&
         internal::Margins(run.problem->model, f).minCoeff() - run.floor >= clearance;
}

// Step 2a: the caller's previous answer, corrected onto the new equilibrium.
// A start far closer to a cone's edge than the previous answer was makes
// Newton's first steps ill-conditioned, so the corrected start must keep at
// least half of the previous answer's clearance above the floor. Returns the
// corrected forces when they are rejected (for the blend of step 2c).
Eigen::VectorXd TryWarmStart(const Run& run, const ForceMatrix& warm, Eigen::VectorXd* x,
                             double* clearance, SolveSummary* s) {
  const GraspModel& model = run.problem->model;
  const int k = model.contact_count();
  if (warm.rows() != k) {
    s->warm_start_note = "warm start has a different number of contacts";
    return {};
  }
  if (!warm.allFinite()) {
    s->warm_start_note = "warm start is not finite";
    return {};
  }
  Eigen::VectorXd w =
      Eigen::Map<const Eigen::VectorXd>(warm.data(), 4 * k) / run.problem->force_scale;
  for (int i = 0; i < k; ++i) {
    for (int j = 0; j < 4; ++j) {
      if (!model.frame(i).active[j]) w[4 * i + j] = 0.0;
    }
  }
  if (run.cones->StrictlyInside(w)) {
    *clearance = 0.5 * (internal::Margins(model, w).minCoeff() - run.floor);
  }
  internal::ProjectOntoEquilibrium(run.context, &w);
  if (ClearEnough(run, w, *clearance)) {
    *x = w;
    s->warm_started = true;
    s->warm_start_note = "warm start accepted";
    s->initial.initializer = Initializer::kWarmStart;
    return {};
  }
  s->warm_start_note = run.cones->StrictlyInside(w)
                           ? "warm start rejected: corrected forces too near a cone's edge"
                           : "warm start rejected: corrected forces leave a friction cone";
  return w;
}

std::optional<SolveSummary> EmitPaperIterates(const Run& run, const internal::PaperIteration& paper,
                                              int count) {
  if (internal::HasCallback(run.context)) {
    for (int c = 1; c <= count; ++c) {
      if (!internal::Emit(run.context, Phase::kInitial, c, paper.At(c), 0.0, c == count)) {
        return Fail(Status::kCancelled, "cancelled during the initial values");
      }
    }
  } else if (!internal::Emit(run.context, Phase::kInitial, count, paper.At(count), 0.0)) {
    return Fail(Status::kCancelled, "cancelled during the initial values");
  }
  return std::nullopt;
}

// The max-margin force can be far larger than the load (the largest margin
// may be reached only as internal forces grow). A few Newton steps on psi
// over the cones tightened to the start's margin bring it to the order of
// the load while keeping that margin.
void ShrinkToTheLoad(const Run& run, double start_margin, Eigen::VectorXd* x) {
  const Problem& p = *run.problem;
  const internal::ConeSet cones(p.model, p.options, 1.0 / (1.0 - start_margin));
  if (!cones.StrictlyInside(*x)) return;
  SolverOptions shrink = p.options;
  // A start, not an answer: five steps take most of the excess force off
  // (the start stays within 100 |f_e|); Newton at the floor does the rest,
  // and the whole solve is faster than with 40 (median 33 vs 40 us).
  shrink.max_iterations = 5;
  shrink.tolerance = 1e-3;
  internal::OptimizeContext c = run.context;
  c.cones = &cones;
  c.options = &shrink;
  c.guard_cones = true;
  c.hooks = nullptr;
  internal::OptimizeResult r = internal::RunNewton(c, *x);
  if (r.x.allFinite() && cones.StrictlyInside(r.x)) *x = std::move(r.x);
}

// Step 2b: safe initial values: the paper's iteration when it gives a start
// strictly inside the (tightened) cones, else the max-margin start. A default
// floor the grasp cannot reach is lowered to half the largest reachable
// margin; a floor or rho_d the caller asked for never is.
std::optional<SolveSummary> FindStart(Run* run, Eigen::VectorXd* x, SolveSummary* s) {
  const Problem& p = *run->problem;
  const int cap = p.options.ResolvedMaxInitialIterations();
  internal::PaperIteration paper(p.model, p.fe, p.options.epsilon, *p.options.delta0);
  const auto usable = [&](const Eigen::VectorXd& f) {
    return !run->guarded || run->cones->StrictlyInside(f);
  };
  // The paper's start at rho_d, then (guarded) with some clearance above the
  // floor, so that Newton does not start on the floor's edge.
  std::vector<double> targets = {p.target};
  if (run->guarded) {
    const double raised = run->floor + 0.05 * (1.0 - run->floor);
    if (raised > p.target) targets.push_back(raised);
  }
  for (double t : targets) {
    const std::optional<int> count = paper.FirstPassing(t);
    if (!count || !usable(paper.At(*count))) continue;
    if (*count > cap) {
      std::ostringstream out;
      out << "safe initial values: eq. (13) needs " << *count
          << " iterations, more than max_initial_iterations = " << cap
          << " (raise it, or epsilon or delta0)";
      return Fail(Status::kInitialLimit, out.str());
    }
    *x = paper.At(*count);
    s->initial.iterations = *count;
    s->initial.initializer = Initializer::kPaperIteration;
    return EmitPaperIterates(*run, paper, *count);
  }

  // The max-margin start: margins above max(rho_d, floor).
  const auto target_of = [&] { return std::max(p.target, run->guarded ? run->floor : 0.0); };
  internal::MaxMarginResult mm = internal::FindMaxMarginStart(p.model, p.fe, target_of(), cap);
  s->initial.iterations = mm.iterations;
  if (mm.limit_reached) {
    std::ostringstream out;
    out << "safe initial values: the max-margin start needs more than "
           "max_initial_iterations = "
        << cap << " Newton steps";
    return Fail(Status::kInitialLimit, out.str());
  }
  if (!mm.found && p.floor_is_default && !mm.best_is_negative && mm.best_margin > 0.0 &&
      p.target < 0.5 * mm.best_margin) {
    const double lowered = 0.5 * mm.best_margin;
    std::ostringstream w;
    w << "the default margin floor " << Format(run->floor)
      << " is above this grasp's largest reachable margin " << Format(mm.best_margin)
      << "; solved with the floor at half of it, " << Format(lowered);
    s->warnings.push_back(w.str());
    run->SetFloor(lowered);
    mm = internal::FindMaxMarginStart(p.model, p.fe, target_of(), cap);
    s->initial.iterations += mm.iterations;
  }
  if (!mm.found || !usable(mm.forces)) {
    std::ostringstream out;
    if (mm.best_is_negative) {
      out << "no force balancing the wrench lies inside every friction cone";
    } else if (mm.best_margin > target_of()) {
      // The search's best point keeps its margin only off the equilibrium:
      // stating that margin would contradict the verdict.
      out << "no start with every safety margin above " << Format(target_of())
          << " balances the wrench (are the contacts' max_normal_force limits too "
             "small for it?)";
    } else {
      out << "no equilibrium force has every safety margin above " << Format(target_of())
          << ": the largest reachable smallest margin is " << Format(mm.best_margin);
    }
    if (!mm.message.empty()) out << " (" << mm.message << ")";
    SolveSummary f = Fail(Status::kMarginUnreachable, out.str());
    f.min_margin = mm.best_is_negative ? -1.0 : mm.best_margin;
    return f;
  }
  *x = mm.forces;
  ShrinkToTheLoad(*run, mm.start_margin, x);
  s->initial.initializer = Initializer::kMaxMargin;
  if (!internal::Emit(run->context, Phase::kInitial, 1, *x, 0.0, /*last=*/true)) {
    return Fail(Status::kCancelled, "cancelled during the initial values");
  }
  return std::nullopt;
}

// Step 2c: an optimum hugs its cones' edges, so after a change of wrench the
// corrected previous answer is often just outside. The segment from it to the
// safe initial values lies in the equilibrium set, and near its safe end
// inside every cone: take the point closest to the previous answer that is
// inside with the clearance wanted.
void BlendWarmStart(const Run& run, const Eigen::VectorXd& rejected, double clearance,
                    Eigen::VectorXd* x, SolveSummary* s) {
  if (rejected.size() == 0 || !run.cones->StrictlyInside(*x)) return;
  for (double tau = 1.0 / 1024; tau <= 0.5; tau *= 2.0) {
    const Eigen::VectorXd blend = (1.0 - tau) * rejected + tau * *x;
    if (ClearEnough(run, blend, clearance)) {
      *x = blend;
      s->warm_started = true;
      s->initial.initializer = Initializer::kWarmStart;
      std::ostringstream note;
      note << "warm start moved " << tau
           << " of the way to the safe initial values to enter the cones";
      s->warm_start_note = note.str();
      return;
    }
  }
}

// Step 3: optimise from x; sets the status.
internal::OptimizeResult Optimize(const Run& run, const Eigen::VectorXd& x, SolveSummary* s) {
  const SolverOptions& o = run.problem->options;
  internal::OptimizeResult r = o.method == Method::kNewton
                                   ? internal::RunNewton(run.context, x)
                                   : internal::RunGradientFlow(run.context, x);
  s->iterations = r.iterations;
  s->violations = r.violations;
  s->newton_decrement = r.decrement;
  if (r.cancelled) {
    s->status = Status::kCancelled;
    s->message = "cancelled during the optimisation";
  } else if (r.converged) {
    s->status = Status::kOptimal;
  } else {
    s->status = Status::kIterationLimit;
    s->message =
        r.message.empty() ? "stopped at max_iterations before the Newton certificate" : r.message;
  }
  return r;
}

// The first contact whose force is outside its cone or limit, or -1.
int FirstOutsideCone(const GraspModel& model, const Eigen::VectorXd& x,
                     const Eigen::VectorXd& margins) {
  for (int i = 0; i < model.contact_count(); ++i) {
    const double f3 = x[4 * i + internal::kNormalSlot];
    const double fmax = model.frame(i).max_normal_force;
    if (!(f3 > 0.0) || !(margins[i] >= 0.0) || (fmax > 0.0 && f3 > fmax)) return i;
  }
  return -1;
}

// Step 4: the answer in the caller's units, with object-frame forces and
// frames; a force outside a cone is never reported as an answer.
void Summarize(const Run& run, const Eigen::VectorXd& x, SolveSummary* s) {
  const Problem& p = *run.problem;
  const GraspModel& model = p.model;
  const double scale = p.force_scale;
  const int k = model.contact_count();
  s->friction_convention = model.convention();
  s->forces = internal::ToForceMatrix(x) * scale;
  s->margins = internal::Margins(model, x);
  s->min_margin = s->margins.minCoeff();
  s->cost = run.cones->Cost(x) * scale;
  s->equilibrium_residual = (model.Apply(x) + p.fe).norm() * scale;
  if (run.guarded) s->margin_floor = run.floor;
  s->frames.resize(k);
  s->object_forces.resize(k, 3);
  s->object_moments.resize(k, 3);
  for (int i = 0; i < k; ++i) {
    const ContactFrame& f = model.frame(i);
    s->frames[i] = {f.tangent, f.bitangent, f.normal};
    const Eigen::RowVector4d fi = s->forces.row(i);
    s->object_forces.row(i) =
        (fi[0] * f.tangent + fi[1] * f.bitangent + fi[2] * f.normal).transpose();
    s->object_moments.row(i) = (fi[3] * f.normal).transpose();
  }
  if (s->ok() || s->status == Status::kCancelled) {
    const int outside = FirstOutsideCone(model, x, s->margins);
    if (outside >= 0 && s->status != Status::kCancelled) {
      std::ostringstream out;
      out << "contact " << outside << " ends outside its friction cone (f3 = "
          << Format(s->forces(outside, internal::kNormalSlot)) << ", margin "
          << Format(s->margins[outside]) << "): not safe to apply";
      if (!s->message.empty()) out << "; " << s->message;
      s->status = Status::kConeViolated;
      s->message = out.str();
    }
  }
}

SolveSummary SolveProblem(const Problem& problem, const SolverOptions& options,
                          const ForceMatrix* warm_start, const SolveHooks& hooks,
                          Clock::time_point t0, SolveSummary s);

SolveSummary SolveImpl(const Grasp& grasp, const Wrench& wrench, const SolverOptions& options,
                       const ForceMatrix* warm_start, const SolveHooks& hooks) {
  const Clock::time_point t0 = Clock::now();
  // The problem's buffers (grasp matrix, factors, frames) are reused by the
  // next solve on this thread; a solve started from a callback of another
  // gets its own.
  thread_local Problem reused;
  thread_local int depth = 0;
  Problem own;
  Problem& problem = depth == 0 ? reused : own;
  struct Depth {
    int& d;
    explicit Depth(int& v) : d(v) { ++d; }
    ~Depth() { --d; }
  } in_solve(depth);
  if (std::optional<SolveSummary> failed = Prepare(grasp, wrench, options, &problem)) {
    return *failed;
  }
  SolveSummary s;
  s.status = Status::kOptimal;
  if (std::optional<std::string> w = OutwardNormalsWarning(problem.model)) {
    s.warnings.push_back(*w);
  }
  if (problem.model.rank() < 6) {
    SolveSummary f = Fail(Status::kInfeasibleWrench, RankMessage(problem));
    f.warnings = s.warnings;
    return f;
  }
  std::optional<double> quality;
  if (options.report_quality) {
    quality = internal::FindLargestMargin(problem.model, problem.fe,
                                          problem.options.ResolvedMaxInitialIterations())
                  .margin;
  }
  SolveSummary solved = SolveProblem(problem, options, warm_start, hooks, t0, std::move(s));
  solved.max_margin = quality;
  return solved;
}

SolveSummary SolveProblem(const Problem& problem, const SolverOptions& options,
                          const ForceMatrix* warm_start, const SolveHooks& hooks,
                          Clock::time_point t0, SolveSummary s) {
  Run run;
  InitRun(problem, hooks, &run);
  const bool optimizing = options.method != Method::kInitialOnly;

  Eigen::VectorXd x;
  Eigen::VectorXd rejected_warm;
  double clearance = 0.0;
  if (warm_start != nullptr && optimizing) {
    rejected_warm = TryWarmStart(run, *warm_start, &x, &clearance, &s);
  }
  if (!s.warm_started) {
    const Clock::time_point ti = Clock::now();
    if (std::optional<SolveSummary> failed = FindStart(&run, &x, &s)) {
      failed->warnings.insert(failed->warnings.begin(), s.warnings.begin(), s.warnings.end());
      failed->total_seconds = Seconds(t0, Clock::now());
      return *failed;
    }
    BlendWarmStart(run, rejected_warm, clearance, &x, &s);
    s.initial.seconds = Seconds(ti, Clock::now());
  }
  s.initial.forces = internal::ToForceMatrix(x) * problem.force_scale;
  s.initial.margins = internal::Margins(problem.model, x);
  const Clock::time_point t1 = Clock::now();
  s.setup_seconds = Seconds(t0, t1);

  if (optimizing) {
    internal::OptimizeResult r = Optimize(run, x, &s);
    if (s.warm_started && (r.stalled || s.status == Status::kIterationLimit)) {
      // Never worse than cold: solve again from the safe initial values
      // (a stream then shows the initial phase again).
      SolveSummary warnings_only;
      warnings_only.warnings = s.warnings;
      SolveSummary cold =
          SolveProblem(problem, options, nullptr, hooks, t0, std::move(warnings_only));
      std::ostringstream note;
      note << "warm start abandoned (" << s.message << " after " << r.iterations
           << " steps from it); solved from the safe initial values";
      cold.warm_start_note = note.str();
      cold.total_seconds = Seconds(t0, Clock::now());
      return cold;
    }
    x = std::move(r.x);
  } else {
    s.message = "safe initial values only (no optimisation requested)";
  }
  const Clock::time_point t2 = Clock::now();
  s.optimize_seconds = Seconds(t1, t2);
  Summarize(run, x, &s);
  s.total_seconds = Seconds(t0, Clock::now());
  return s;
}

}  // namespace

double MaxMargin(const Grasp& grasp, const Wrench& wrench, const SolverOptions& options,
                 std::string* error) {
  Problem p;
  if (std::optional<SolveSummary> failed = Prepare(grasp, wrench, options, &p)) {
    if (error) *error = failed->message;
    return std::numeric_limits<double>::quiet_NaN();
  }
  if (p.model.rank() < 6) {
    if (error) *error = RankMessage(p);
    return std::numeric_limits<double>::quiet_NaN();
  }
  return internal::FindLargestMargin(p.model, p.fe, p.options.ResolvedMaxInitialIterations())
      .margin;
}

double Cost(const Grasp& grasp, const Wrench& wrench, const ForceMatrix& forces,
            const SolverOptions& options) {
  Problem p;
  const int k = static_cast<int>(grasp.contacts.size());
  if (forces.rows() != k || Prepare(grasp, wrench, options, &p).has_value()) {
    return std::numeric_limits<double>::quiet_NaN();
  }
  const internal::ConeSet cones(p.model, p.options,
                                1.0 / (1.0 - options.margin_floor.value_or(0.0)));
  const Eigen::VectorXd x = Eigen::Map<const Eigen::VectorXd>(forces.data(), 4 * k) / p.force_scale;
  return cones.Cost(x) * p.force_scale;
}

SolveSummary Solve(const Grasp& grasp, const Wrench& wrench, const SolverOptions& options,
                   const ForceMatrix* warm_start, const IterationCallback& callback) {
  SolveHooks hooks;
  hooks.on_iteration = callback;
  return Solve(grasp, wrench, options, warm_start, hooks);
}

SolveSummary Solve(const Grasp& grasp, const Wrench& wrench, const SolverOptions& options,
                   const ForceMatrix* warm_start, const SolveHooks& hooks) {
  try {
    return SolveImpl(grasp, wrench, options, warm_start, hooks);
  } catch (const std::exception& e) {
    // Allocation failure or an exception from the callback: never escapes.
    return Fail(Status::kInternalError, std::string("internal error: ") + e.what());
  } catch (...) {
    return Fail(Status::kInternalError, "internal error");
  }
}

}  // namespace grasp
