// Orchestration of a solve: validate, find a start (warm, the paper's
// iteration, or the max-margin start), optimise, summarise.
#include "grasp/core/solver.h"

#include <Eigen/Cholesky>
#include <Eigen/Geometry>  // the load scale's cross product
#include <chrono>
#include <cmath>
#include <cstdio>
#include <exception>
#include <limits>
#include <memory>
#include <new>
#include <sstream>

#include "friction_cone.h"
#include "grasp/core/grasp_model.h"
#include "initial_values.h"
#include "max_margin.h"
#include "newton_workspace.h"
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

// Every field back to its default but the warnings, keeping the storage of
// the strings, the vectors and the matrices (a success overwrites them all).
void ClearForASolve(SolveSummary* s) {
  s->status = Status::kInvalidInput;
  s->message.clear();
  s->friction_convention = FrictionConvention::kCoulomb;
  s->initial.iterations = 0;
  s->initial.initializer = Initializer::kNone;
  s->initial.seconds = 0.0;
  s->margin_floor.reset();
  s->max_margin.reset();
  s->max_margin_certified = false;
  s->cost = 0.0;
  s->iterations = 0;
  s->min_margin = 0.0;
  s->equilibrium_residual = 0.0;
  s->warm_started = false;
  s->warm_start_note.clear();
  s->violations.clear();
  s->newton_decrement = 0.0;
  s->setup_seconds = 0.0;
  s->optimize_seconds = 0.0;
  s->total_seconds = 0.0;
}

// A failed solve: no forces, the warnings found so far, the status and why.
void Fail(Status status, std::string message, SolveSummary* s) {
  ClearForASolve(s);
  s->forces.resize(0, 4);
  s->margins.resize(0);
  s->object_forces.resize(0, 3);
  s->object_moments.resize(0, 3);
  s->frames.clear();
  s->initial.forces.resize(0, 4);
  s->initial.margins.resize(0);
  s->status = status;
  s->message = std::move(message);
}

std::string Format(double v) {
  std::ostringstream out;
  out.precision(4);
  out << v;
  return out.str();
}

// The contacts' centroid (k > 0).
Eigen::Vector3d Centroid(const GraspModel& model) {
  Eigen::Vector3d c = Eigen::Vector3d::Zero();
  for (const ContactFrame& f : model.frames()) c += f.position;
  return c / model.contact_count();
}

// The load scale F (see SolverOptions): forces are solved as multiples of it.
// The torque is taken about the contacts' centroid c and divided by their
// RMS distance from it, so that F (and with it the default barrier weight)
// is the same wherever the caller puts the origin: about the origin, moving
// a grasp 200 mm changed F from 10 to 5.6 and a contact's force by 44 %.
double LoadScale(const GraspModel& model, const Wrench& wrench) {
  const int k = model.contact_count();
  const Eigen::Vector3d c = k > 0 ? Centroid(model) : Eigen::Vector3d::Zero();
  double sum_r2 = 0.0, sum_p2 = 0.0;
  for (int i = 0; i < k; ++i) {
    sum_r2 += (model.frame(i).position - c).squaredNorm();
    sum_p2 += model.frame(i).position.squaredNorm();
  }
  const double spread = std::sqrt(sum_r2 / std::max(k, 1));
  const double force = wrench.force.norm();
  double f = force;
  if (spread > 1e-9 * std::sqrt(sum_p2 / std::max(k, 1))) {
    f = std::max(force, (wrench.torque - c.cross(wrench.force)).norm() / spread);
  } else if (force == 0.0) {
    f = wrench.torque.norm();  // (coincident contacts under a pure torque: no length to use)
  }
  return f > 0.0 && std::isfinite(f) ? f : 1.0;
}

// The same contacts, exactly (a NaN never matches, so invalid input is
// always validated anew).
bool SameContacts(const Grasp& a, const Grasp& b) {
  if (a.contacts.size() != b.contacts.size()) return false;
  const auto same = [](const std::optional<Eigen::Vector3d>& u,
                       const std::optional<Eigen::Vector3d>& v) {
    return u.has_value() == v.has_value() && (!u || *u == *v);
  };
  for (size_t i = 0; i < a.contacts.size(); ++i) {
    const Contact& p = a.contacts[i];
    const Contact& q = b.contacts[i];
    if (!(p.position == q.position && p.normal == q.normal && same(p.tangent, q.tangent) &&
          same(p.bitangent, q.bitangent) && p.model == q.model && p.friction == q.friction &&
          p.torsional_friction == q.torsional_friction &&
          p.max_normal_force == q.max_normal_force)) {
      return false;
    }
  }
  return true;
}

// A validated problem in units of F, with every default resolved.
struct Problem {
  // The model of the last grasp built, kept while the next solves are of
  // the same grasp (its QR factorisation is then not redone).
  GraspModel model;
  Grasp built_from;
  bool built = false;
  Vector6d fe = Vector6d::Zero();  // f_e / F
  double force_scale = 1.0;        // F
  SolverOptions options;           // weights, delta0 and step in units of F
  // The floor the method keeps (nullopt: the unguarded flow) and whether the
  // caller asked for it (directly or through rho_d) or it is the default.
  std::optional<double> floor;
  bool floor_is_default = false;
  double target = 0.0;  // rho_d of the initial values
};

// Step 1: validate the input and put it in units of F. On invalid input
// returns false with *error naming the field.
bool Prepare(const Grasp& grasp, const Wrench& wrench, const SolverOptions& options, Problem* p,
             std::string* error) {
  const int k = static_cast<int>(grasp.contacts.size());
  if (!wrench.force.allFinite()) {
    *error = "wrench.force is not finite";
    return false;
  }
  if (!wrench.torque.allFinite()) {
    *error = "wrench.torque is not finite";
    return false;
  }
  // Squares of ~1e160 overflow in the solve's norms: such loads came back
  // MARGIN_UNREACHABLE ("no force ... lies inside every friction cone"),
  // which says nothing about the grasp. The bound is the positions' one.
  constexpr double kMaxLoad = 1e100;
  if (wrench.force.cwiseAbs().maxCoeff() > kMaxLoad) {
    *error = "wrench.force is too large: a component beyond 1e100 overflows the solve";
    return false;
  }
  if (wrench.torque.cwiseAbs().maxCoeff() > kMaxLoad) {
    *error = "wrench.torque is too large: a component beyond 1e100 overflows the solve";
    return false;
  }
  if (std::string e = options.Validate(k); !e.empty()) {
    *error = std::move(e);
    return false;
  }
  if (p->built && p->model.convention() == options.friction_convention &&
      SameContacts(grasp, p->built_from)) {
    p->model.RestoreNormalLimits(grasp);
  } else {
    p->built = false;
    if (!GraspModel::Build(grasp, options.friction_convention, &p->model, error)) return false;
    p->built_from = grasp;
    p->built = true;
  }
  // A load below 1e-100 (squares below 1e-200) underflows the load scale's
  // norm: a 5e-300 load was solved in units of 1, its answer squeezing
  // 1e298 times the load with no warning. Such a load is a units mistake
  // or a zero meant; zero itself is fine (internal forces only).
  constexpr double kMinLoad = 1e-100;
  const double load =
      std::max(wrench.force.stableNorm(), wrench.torque.stableNorm() / p->model.length_scale());
  if (load > 0.0 && load < kMinLoad) {
    *error =
        "wrench is too small: |force| and |torque| / the grasp's size below 1e-100 underflow "
        "the solve (send 0 for no load)";
    return false;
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
  return true;
}

// Inward normals point into the object: on a convex object every inward
// normal n at p has n . (c - p) >= 0 for any point c of it, the contacts'
// centroid included (which does not depend on the normals' signs). Most
// normals pointing away from the centroid, or one turned right round from
// it, is a likely sign error, and never so on a convex grasp. (The point
// nearest every normal line, used before, lies outside thin objects, far
// along a pinch's two lines: it warned inward grasps on ellipsoids.)
void AddOutwardNormalsWarning(const GraspModel& model, std::vector<std::string>* warnings) {
  const int k = model.contact_count();
  if (k < 2) return;
  const Eigen::Vector3d centroid = Centroid(model);
  // n . (c - p) / |c - p|: the cosine of a normal's angle to the centroid.
  const auto towards = [&](int i) {
    const ContactFrame& f = model.frame(i);
    const Eigen::Vector3d to = centroid - f.position;
    const double length = to.norm();
    return length > 0.0 ? f.normal.dot(to) / length : 0.0;
  };
  // Over 120 degrees off: one flipped normal of four on the paper's sphere
  // was solved OPTIMAL at 98 times the load, unwarned, that finger pulling
  // the surface.
  constexpr double kTurnedRound = -0.5;
  int outward = 0, turned = 0;
  for (int i = 0; i < k; ++i) {
    const double c = towards(i);
    outward += c < 0.0;
    turned += c < kTurnedRound;
  }
  const bool most = 2 * outward > k;
  if (!most && turned == 0) return;
  const double bound = most ? 0.0 : kTurnedRound;
  // Only a warning formats (and allocates).
  std::ostringstream out;
  const int listed = most ? outward : turned;
  out << (listed == 1 ? "the normal of contact " : "normals of contacts ");
  for (int i = 0, n = 0; i < k; ++i) {
    if (towards(i) < bound) out << (n++ ? ", " : "") << i;
  }
  out << (listed == 1 ? " points" : " point")
      << " away from the contacts' centroid; normals must point into the object";
  warnings->push_back(out.str());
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

}  // namespace

namespace internal {

// Everything a solve keeps for the next: the problem, the cones, the start's
// and Newton's buffers. Their sizes follow the grasp's, so repeated solves of
// one size allocate nothing.
struct SolveWorkspace {
  Problem problem;
  double floor = 0.0;  // the floor the cones are tightened by (0 without one)
  bool guarded = false;
  ConeSet cones;
  OptimizeContext context;
  NewtonWorkspace newton;
  PaperIteration paper;
  // The optimisation runs on result.x: the start, then the answer.
  OptimizeResult result;
  // The max-margin start's shrink (ShrinkToTheLoad).
  ConeSet shrink_cones;
  OptimizeResult shrink;
  // A warm start, corrected; kept when rejected, for the blend.
  Eigen::VectorXd warm;
  bool has_rejected = false;
  Eigen::VectorXd scratch;  // a blend, or a traced paper iterate
  // The quality (report_quality), computed before the solve: where its
  // proof decides, a refusal takes it instead of searching.
  std::optional<internal::LargestMarginResult> quality;

  void SetFloor(double rho_min) {
    floor = rho_min;
    cones.Reset(problem.model, problem.options, 1.0 / (1.0 - rho_min));
    context.cones = &cones;
  }
};

}  // namespace internal

namespace {

using internal::SolveWorkspace;

void InitRun(const SolveHooks& hooks, SolveWorkspace* run) {
  const Problem& p = run->problem;
  run->guarded = p.floor.has_value();
  run->context.model = &p.model;
  run->context.rhs = -p.fe;
  run->context.options = &p.options;
  run->context.guard_cones = run->guarded;
  run->context.hooks = &hooks;
  run->context.force_scale = p.force_scale;
  run->context.newton = &run->newton;
  run->SetFloor(p.floor.value_or(0.0));
}

bool ClearEnough(const SolveWorkspace& run, const Eigen::VectorXd& f, double clearance) {
  return run.cones.StrictlyInside(f) &&
         internal::MinMargin(run.problem.model, f) - run.floor >= clearance;
}

// Step 2a: the caller's previous answer, corrected onto the new equilibrium.
// A start far closer to a cone's edge than the previous answer was makes
// Newton's first steps ill-conditioned, so the corrected start must keep at
// least half of the previous answer's clearance above the floor. Keeps the
// corrected forces when they are rejected (for the blend of step 2c).
void TryWarmStart(SolveWorkspace* run, const ForceMatrix& warm, Eigen::VectorXd* x,
                  double* clearance, SolveSummary* s) {
  const GraspModel& model = run->problem.model;
  const int k = model.contact_count();
  // Room for the longest note but an abandoned start's: a fresh summary's
  // note then allocates once, though a rejection may be followed by a blend.
  s->warm_start_note.reserve(96);
  if (warm.rows() != k) {
    s->warm_start_note = "warm start has a different number of contacts";
    return;
  }
  if (!warm.allFinite()) {
    s->warm_start_note = "warm start is not finite";
    return;
  }
  Eigen::VectorXd& w = run->warm;
  w = Eigen::Map<const Eigen::VectorXd>(warm.data(), 4 * k) / run->problem.force_scale;
  for (int i = 0; i < k; ++i) {
    for (int j = 0; j < 4; ++j) {
      if (!model.frame(i).active[j]) w[4 * i + j] = 0.0;
    }
  }
  if (run->cones.StrictlyInside(w)) {
    *clearance = 0.5 * (internal::MinMargin(model, w) - run->floor);
  }
  internal::ProjectOntoEquilibrium(run->context, &w);
  if (ClearEnough(*run, w, *clearance)) {
    *x = w;
    s->warm_started = true;
    s->warm_start_note = "warm start accepted";
    s->initial.initializer = Initializer::kWarmStart;
    return;
  }
  s->warm_start_note = run->cones.StrictlyInside(w)
                           ? "warm start rejected: corrected forces too near a cone's edge"
                           : "warm start rejected: corrected forces leave a friction cone";
  run->has_rejected = true;
}

// The paper's iterates 1..count (x is the last), traced; false when the
// solve was cancelled.
bool EmitPaperIterates(SolveWorkspace* run, const Eigen::VectorXd& x, int count) {
  if (internal::HasCallback(run->context)) {
    for (int c = 1; c <= count; ++c) {
      run->paper.At(c, &run->scratch);
      if (!internal::Emit(run->context, Phase::kInitial, c, run->scratch, 0.0, c == count)) {
        return false;
      }
    }
    return true;
  }
  return internal::Emit(run->context, Phase::kInitial, count, x, 0.0);
}

// The max-margin force can be far larger than the load (the largest margin
// may be reached only as internal forces grow). A few Newton steps on psi
// over the cones tightened to the start's margin bring it to the order of
// the load while keeping that margin.
void ShrinkToTheLoad(SolveWorkspace* run, double start_margin, Eigen::VectorXd* x) {
  const Problem& p = run->problem;
  internal::ConeSet& cones = run->shrink_cones;
  cones.Reset(p.model, p.options, 1.0 / (1.0 - start_margin));
  if (!cones.StrictlyInside(*x)) return;
  SolverOptions shrink = p.options;
  // A start, not an answer: five steps take most of the excess force off
  // (the start stays within 100 |f_e|); Newton at the floor does the rest,
  // and the whole solve is faster than with 40 (median 33 vs 40 us).
  shrink.max_iterations = 5;
  shrink.tolerance = 1e-3;
  internal::OptimizeContext c = run->context;
  c.cones = &cones;
  c.options = &shrink;
  c.guard_cones = true;
  c.hooks = nullptr;
  internal::OptimizeResult& r = run->shrink;
  r.x = *x;
  internal::RunNewton(c, &r);
  if (r.x.allFinite() && cones.StrictlyInside(r.x)) x->swap(r.x);
}

// Step 2b: safe initial values: the paper's iteration when it gives a start
// strictly inside the (tightened) cones, else the max-margin start. A default
// floor the grasp does not reach is lowered to half the largest margin found
// (the quality's, when known); a floor or rho_d the caller asked for never
// is. Returns false with the failure in *s.
bool FindStart(SolveWorkspace* run, Eigen::VectorXd* x, SolveSummary* s) {
  const Problem& p = run->problem;
  const int cap = p.options.ResolvedMaxInitialIterations();
  internal::PaperIteration& paper = run->paper;
  paper.Reset(p.model, p.fe, p.options.epsilon, *p.options.delta0);
  const auto usable = [&](const Eigen::VectorXd& f) {
    return !run->guarded || run->cones.StrictlyInside(f);
  };
  // The paper's start at rho_d, then (guarded) with some clearance above the
  // floor, so that Newton does not start on the floor's edge.
  double targets[2] = {p.target, 0.0};
  int target_count = 1;
  if (run->guarded) {
    const double raised = run->floor + 0.05 * (1.0 - run->floor);
    if (raised > p.target) targets[target_count++] = raised;
  }
  for (int ti = 0; ti < target_count; ++ti) {
    const std::optional<int> count = paper.FirstPassing(targets[ti]);
    if (!count) continue;
    paper.At(*count, x);
    if (!usable(*x)) continue;
    if (*count > cap) {
      std::ostringstream out;
      out << "safe initial values: eq. (13) needs " << *count
          << " iterations, more than max_initial_iterations = " << cap
          << " (raise it, or epsilon or delta0)";
      Fail(Status::kInitialLimit, out.str(), s);
      return false;
    }
    s->initial.iterations = *count;
    s->initial.initializer = Initializer::kPaperIteration;
    if (!EmitPaperIterates(run, *x, *count)) {
      Fail(Status::kCancelled, "cancelled during the initial values", s);
      return false;
    }
    return true;
  }

  // The max-margin start: margins above max(rho_d, floor). It allocates (its
  // searches' iterates and probes, and the shrink's options).
  const auto target_of = [&] { return std::max(p.target, run->guarded ? run->floor : 0.0); };
  const internal::LargestMarginResult* known = run->quality ? &*run->quality : nullptr;
  internal::MaxMarginResult mm =
      internal::FindMaxMarginStart(p.model, p.fe, target_of(), cap, false, false, known);
  s->initial.iterations = mm.iterations;
  if (mm.limit_reached) {
    std::ostringstream out;
    out << "safe initial values: the max-margin start needs more than "
           "max_initial_iterations = "
        << cap << " Newton steps";
    Fail(Status::kInitialLimit, out.str(), s);
    return false;
  }
  // (Only a floor above the best margin is lowered: a search that found a
  // margin above the floor but no start, as under max_normal_force limits
  // too small for the load, was "lowered" to a floor above the default.)
  if (!mm.found && p.floor_is_default && !mm.best_is_negative && mm.best_margin > 0.0 &&
      mm.best_margin <= target_of() && p.target < 0.5 * mm.best_margin) {
    const double lowered = 0.5 * mm.best_margin;
    std::ostringstream w;
    w << "the default margin floor " << Format(run->floor);
    if (mm.best_is_the_quality) {
      w << " is above this grasp's largest reachable margin " << Format(mm.best_margin);
    } else {
      w << " was not reached (the largest smallest margin found is " << Format(mm.best_margin)
        << ")";
    }
    w << "; solved with the floor at half of it, " << Format(lowered);
    s->warnings.push_back(w.str());
    run->SetFloor(lowered);
    mm = internal::FindMaxMarginStart(p.model, p.fe, target_of(), cap, false, false, known);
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
    } else if (mm.refusal_proved) {
      out << "no equilibrium force has every safety margin above " << Format(target_of()) << ": ";
      // A dual point proves the target out of reach. The searches' best is
      // a lower bound of the largest margin (up to ~7e-3 short of it on
      // RandomCases(1500, 23)); the quality is the largest to 1e-4.
      if (mm.best_is_the_quality) {
        out << "the largest reachable smallest margin is " << Format(mm.best_margin)
            << " (the grasp's quality)";
      } else {
        out << "the largest smallest margin found is " << Format(mm.best_margin);
      }
    } else {
      // The searches fell short and no dual point proves the rest out of
      // reach: the message must not say more than that.
      out << "no equilibrium force with every safety margin above " << Format(target_of())
          << " was found (nor proved not to exist): the largest smallest margin found is "
          << Format(mm.best_margin);
    }
    if (!mm.message.empty()) out << " (" << mm.message << ")";
    Fail(Status::kMarginUnreachable, out.str(), s);
    s->min_margin = mm.best_is_negative ? -1.0 : mm.best_margin;
    // A best margin above the target that no start keeps is no margin of a
    // balancing force within the limits (limits far below the load stated
    // 0.29 where the quality is -1): the quality, where known, is.
    if (mm.best_margin > target_of() && run->quality) {
      s->min_margin = std::min(s->min_margin, run->quality->margin);
    }
    return false;
  }
  *x = mm.forces;
  ShrinkToTheLoad(run, mm.start_margin, x);
  s->initial.initializer = Initializer::kMaxMargin;
  if (!internal::Emit(run->context, Phase::kInitial, 1, *x, 0.0, /*last=*/true)) {
    Fail(Status::kCancelled, "cancelled during the initial values", s);
    return false;
  }
  return true;
}

// Step 2c: an optimum hugs its cones' edges, so after a change of wrench the
// corrected previous answer is often just outside. The segment from it to the
// safe initial values lies in the equilibrium set, and near its safe end
// inside every cone: take the point closest to the previous answer that is
// inside with the clearance wanted.
void BlendWarmStart(SolveWorkspace* run, double clearance, Eigen::VectorXd* x, SolveSummary* s) {
  if (!run->has_rejected || !run->cones.StrictlyInside(*x)) return;
  const Eigen::VectorXd& rejected = run->warm;
  Eigen::VectorXd& blend = run->scratch;
  for (double tau = 1.0 / 1024; tau <= 0.5; tau *= 2.0) {
    blend = (1.0 - tau) * rejected + tau * *x;
    if (ClearEnough(*run, blend, clearance)) {
      x->swap(blend);
      s->warm_started = true;
      s->initial.initializer = Initializer::kWarmStart;
      // Into the note's kept storage (%g reads tau as a stream does).
      char note[128];
      std::snprintf(note, sizeof note,
                    "warm start moved %g of the way to the safe initial values to enter the cones",
                    tau);
      s->warm_start_note = note;
      return;
    }
  }
}

// The first contact pressed by less than 1e-9 of the largest normal force.
// Where the equilibrium pins a contact's force at 0 (seen on a box held by
// frictionless contacts and one hard finger: only the finger's friction
// could balance that contact, and nothing balances the finger's torque),
// both starts leave it at ~1e-31 of the load, psi's barrier there is ~1e27
// times the rest, and Newton, lifting such a contact ~2x per step, stalls.
struct Unpressed {
  int contact;
  double share;  // its normal force over the largest
};
std::optional<Unpressed> NearlyUnpressedContact(const Eigen::VectorXd& f) {
  const auto normals = internal::ForceRows(f).col(internal::kNormalSlot);
  const double largest = normals.maxCoeff();
  for (int i = 0; i < normals.size(); ++i) {
    if (!(normals[i] >= 1e-9 * largest)) return Unpressed{i, normals[i] / largest};
  }
  return std::nullopt;
}

// Step 3: optimise from run->result.x; sets the status.
void Optimize(SolveWorkspace* run, SolveSummary* s) {
  const SolverOptions& o = run->problem.options;
  internal::OptimizeResult& r = run->result;
  if (o.method == Method::kNewton) {
    internal::RunNewton(run->context, &r);
  } else {
    internal::RunGradientFlow(run->context, &r);
  }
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
    if (r.message.empty()) {
      s->message = "stopped at max_iterations before the Newton certificate";
    } else {
      s->message = r.message;
    }
    const std::optional<Unpressed> unpressed =
        o.method == Method::kNewton ? NearlyUnpressedContact(r.x) : std::nullopt;
    if (unpressed) {
      std::ostringstream out;
      out << "; contact " << unpressed->contact << " is pressed by only "
          << Format(unpressed->share)
          << " of the largest normal force and Newton cannot lift it: the equilibrium likely "
             "pins its force at 0 (no balancing force presses it), and psi then has no minimum";
      s->message += out.str();
    }
  }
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

// An answer whose largest normal force is this many times the load squeezes
// the object far harder than it weighs. Default solves stay below ~20x as a
// rule, while optima at floors near the grasp's largest margin need
// hundreds (tests/bench/near_floors prints both), which no hand may apply.
constexpr double kSqueezeWarningRatio = 100.0;

void AddSqueezeWarning(const SolveWorkspace& run, const Eigen::VectorXd& x, SolveSummary* s) {
  const Problem& p = run.problem;
  if (p.fe.isZero(0.0)) return;  // no load to compare with
  Eigen::Index largest = 0;
  // x is in units of the load.
  const double ratio = internal::ForceRows(x).col(internal::kNormalSlot).maxCoeff(&largest);
  if (!(ratio > kSqueezeWarningRatio)) return;
  std::ostringstream out;
  out << "contact " << largest << "'s normal force " << Format(ratio * p.force_scale) << " is "
      << Format(ratio) << " times the load (" << Format(p.force_scale)
      << ", the larger of |force| and |torque about the contacts' centroid| / their spread): ";
  if (p.options.method == Method::kInitialOnly) {
    out << "the initial values squeeze that hard; optimising may lower them";
  } else if (s->status != Status::kOptimal) {
    out << "the solve stopped before its optimum, which may squeeze less";
  } else if (run.guarded && run.floor > 0.0) {
    out << "the optimum at this margin floor squeezes that hard (a lower floor, or "
           "max_normal_force on the contacts, bounds it)";
  } else {
    out << "the optimum squeezes that hard (max_normal_force on the contacts bounds it)";
  }
  s->warnings.push_back(out.str());
}

// Step 4: the answer in the caller's units, with object-frame forces and
// frames; a force outside a cone is never reported as an answer.
void Summarize(const SolveWorkspace& run, const Eigen::VectorXd& x, SolveSummary* s) {
  const Problem& p = run.problem;
  const GraspModel& model = p.model;
  const double scale = p.force_scale;
  const int k = model.contact_count();
  s->friction_convention = model.convention();
  s->forces = internal::ForceRows(x) * scale;
  internal::Margins(model, x, &s->margins);
  s->min_margin = s->margins.minCoeff();
  s->cost = run.cones.Cost(x) * scale;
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
      const double f3 = s->forces(outside, internal::kNormalSlot);
      const double limit = model.frame(outside).max_normal_force * scale;
      if (limit > 0.0 && f3 > limit && s->margins[outside] >= 0.0) {
        out << "contact " << outside << " ends above its max_normal_force (f3 = " << Format(f3)
            << " > " << Format(limit) << "): not safe to apply";
      } else {
        out << "contact " << outside << " ends outside its friction cone (f3 = " << Format(f3)
            << ", margin " << Format(s->margins[outside]) << "): not safe to apply";
      }
      if (!s->message.empty()) out << "; " << s->message;
      s->status = Status::kConeViolated;
      s->message = out.str();
    }
  }
  if (s->ok()) AddSqueezeWarning(run, x, s);
}

void SolveProblem(SolveWorkspace* run, const SolverOptions& options, const ForceMatrix* warm_start,
                  const SolveHooks& hooks, Clock::time_point t0, SolveSummary* s) {
  const Problem& problem = run->problem;
  InitRun(hooks, run);
  const bool optimizing = options.method != Method::kInitialOnly;

  Eigen::VectorXd& x = run->result.x;  // the start, optimised in place
  run->has_rejected = false;
  double clearance = 0.0;
  if (warm_start != nullptr && optimizing) TryWarmStart(run, *warm_start, &x, &clearance, s);
  if (!s->warm_started) {
    const Clock::time_point ti = Clock::now();
    if (!FindStart(run, &x, s)) {
      s->total_seconds = Seconds(t0, Clock::now());
      return;
    }
    BlendWarmStart(run, clearance, &x, s);
    s->initial.seconds = Seconds(ti, Clock::now());
  }
  s->initial.forces = internal::ForceRows(x) * problem.force_scale;
  internal::Margins(problem.model, x, &s->initial.margins);
  const Clock::time_point t1 = Clock::now();
  s->setup_seconds = Seconds(t0, t1);

  if (optimizing) {
    Optimize(run, s);
    const internal::OptimizeResult& r = run->result;
    if (s->warm_started && (r.stalled || s->status == Status::kIterationLimit)) {
      // Never worse than cold: solve again from the safe initial values
      // (a stream then shows the initial phase again).
      std::ostringstream note;
      note << "warm start abandoned (" << s->message << " after " << r.iterations
           << " steps from it); solved from the safe initial values";
      ClearForASolve(s);
      SolveProblem(run, options, nullptr, hooks, t0, s);
      s->warm_start_note = note.str();
      s->total_seconds = Seconds(t0, Clock::now());
      return;
    }
  } else {
    s->message = "safe initial values only (no optimisation requested)";
  }
  const Clock::time_point t2 = Clock::now();
  s->optimize_seconds = Seconds(t1, t2);
  Summarize(*run, x, s);
  s->total_seconds = Seconds(t0, Clock::now());
}

void SolveInto(SolveWorkspace* run, const Grasp& grasp, const Wrench& wrench,
               const SolverOptions& options, const ForceMatrix* warm_start, const SolveHooks& hooks,
               SolveSummary* s) {
  const Clock::time_point t0 = Clock::now();
  ClearForASolve(s);
  s->warnings.clear();
  std::string error;
  if (!Prepare(grasp, wrench, options, &run->problem, &error)) {
    Fail(Status::kInvalidInput, std::move(error), s);
    return;
  }
  s->status = Status::kOptimal;
  AddOutwardNormalsWarning(run->problem.model, &s->warnings);
  if (run->problem.model.rank() < 6) {
    Fail(Status::kInfeasibleWrench, RankMessage(run->problem), s);
    if (options.report_quality) {
      // So that a planner ranks these with the rest. No force balances a
      // wrench off G's range: the quality's floor, -1, exactly. In the range
      // the grasp is refused all the same, and -1 is then a lower bound.
      s->max_margin = -1.0;
      s->max_margin_certified = run->problem.model.RangeResidual(run->problem.fe) > 1e-9;
    }
    return;
  }
  run->quality.reset();
  if (options.report_quality) {
    // The quality's search allocates (its probes and iterates; the phase-I
    // system is kept per thread, max_margin.cc).
    run->quality = internal::FindLargestMargin(run->problem.model, run->problem.fe,
                                               run->problem.options.ResolvedMaxInitialIterations());
  }
  SolveProblem(run, options, warm_start, hooks, t0, s);
  if (run->quality) {
    s->max_margin = run->quality->margin;
    s->max_margin_certified = run->quality->certified();
  }
}

// An exception inside the core (allocation failure, or one thrown by a
// callback) never escapes: the summary says so.
void InternalError(const char* what, SolveSummary* s) {
  s->warnings.clear();
  Fail(Status::kInternalError, what ? std::string("internal error: ") + what : "internal error", s);
}

// Eigen frees a buffer before it allocates its new size, so after a failed
// resize the workspaces kept between solves can hold freed storage: the
// thread's are dropped (leaked, not destroyed, which could free twice), and
// its next solve builds new ones.
void DropThreadWorkspaces() {
  internal::DropThreadPhaseOneBuffers();
  internal::DropThreadNewtonWorkspace();
}

}  // namespace

Solver::Solver() : workspace_(std::make_unique<internal::SolveWorkspace>()) {}
Solver::~Solver() = default;
Solver::Solver(Solver&&) noexcept = default;
Solver& Solver::operator=(Solver&&) noexcept = default;

void Solver::Solve(const Grasp& grasp, const Wrench& wrench, const SolverOptions& options,
                   const ForceMatrix* warm_start, const SolveHooks& hooks, SolveSummary* summary) {
  try {
    // A moved-from solver gets a new workspace.
    if (!workspace_) workspace_ = std::make_unique<internal::SolveWorkspace>();
    SolveInto(workspace_.get(), grasp, wrench, options, warm_start, hooks, summary);
  } catch (const std::bad_alloc& e) {
    (void)workspace_.release();  // as the thread's, below
    DropThreadWorkspaces();
    InternalError(e.what(), summary);
  } catch (const std::exception& e) {
    InternalError(e.what(), summary);
  } catch (...) {
    InternalError(nullptr, summary);
  }
}

double MaxMargin(const Grasp& grasp, const Wrench& wrench, const SolverOptions& options,
                 std::string* error) {
  try {
    Problem p;
    std::string message;
    if (!Prepare(grasp, wrench, options, &p, &message)) {
      if (error) *error = message;
      return std::numeric_limits<double>::quiet_NaN();
    }
    if (p.model.rank() < 6) {
      if (error) *error = RankMessage(p);
      return std::numeric_limits<double>::quiet_NaN();
    }
    return internal::FindLargestMargin(p.model, p.fe, p.options.ResolvedMaxInitialIterations())
        .margin;
  } catch (const std::bad_alloc&) {
    DropThreadWorkspaces();
    try {
      if (error) *error = "internal error: out of memory";
    } catch (...) {  // the message's own allocation failed: NaN says enough
    }
    return std::numeric_limits<double>::quiet_NaN();
  }
}

double Cost(const Grasp& grasp, const Wrench& wrench, const ForceMatrix& forces,
            const SolverOptions& options) {
  Problem p;
  std::string error;
  const int k = static_cast<int>(grasp.contacts.size());
  if (forces.rows() != k || !Prepare(grasp, wrench, options, &p, &error)) {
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
  SolveSummary s;
  try {
    // One solver per thread, its workspace reused by the next solve on the
    // thread (graspd's workers call this): only the returned summary's own
    // storage is allocated. A solve started from a callback of another on
    // the same thread gets a solver of its own.
    thread_local Solver reused;
    thread_local int depth = 0;
    if (depth > 0) {
      Solver own;
      own.Solve(grasp, wrench, options, warm_start, hooks, &s);
      return s;
    }
    struct Depth {
      int& d;
      explicit Depth(int& v) : d(v) { ++d; }
      ~Depth() { --d; }
    } in_solve(depth);
    reused.Solve(grasp, wrench, options, warm_start, hooks, &s);
  } catch (const std::exception& e) {
    InternalError(e.what(), &s);
  } catch (...) {
    InternalError(nullptr, &s);
  }
  return s;
}

}  // namespace grasp
