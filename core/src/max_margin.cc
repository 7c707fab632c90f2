#include "max_margin.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>
#include <sstream>
#include <vector>

#include "block_kkt.h"
#include "friction_cone.h"
#include "initial_values.h"

namespace grasp::internal {
namespace {

constexpr int kS = 0;  // global variable indices
constexpr int kU = 1;
// Centring tolerance (lambda^2) of each barrier stage.
constexpr double kCentred = 1e-10;

struct PhaseOneResult {
  bool feasible = false;  // found u > 0
  double u = -std::numeric_limits<double>::infinity();
  double u_upper = std::numeric_limits<double>::infinity();
  Eigen::VectorXd h;
  double s = 0.0;
  int steps = 0;
};

class PhaseOne {
 public:
  PhaseOne(const GraspModel& model, const Vector6d& rhs)
      : model_(model), k_(model.contact_count()) {
    rows_.setZero(7, 4 * k_);
    rows_.topRows(6) = model.scaled_matrix();
    for (int i = 0; i < k_; ++i) rows_(6, 4 * i + kNormalSlot) = 1.0;
    global_rows_.setZero(7, 2);
    global_rows_.block<6, 1>(0, kS) = -model.ScaleRows(rhs);
    global_rows_(6, kS) = 1.0;
    degree_ = 1.0;  // log s
    for (int i = 0; i < k_; ++i) {
      const ContactFrame& f = model.frame(i);
      degree_ += f.model == ContactModel::kFrictionless ? 1.0 : 2.0;
      if (f.max_normal_force > 0.0) degree_ += 1.0;
    }
  }

  // Barrier F = -T u - sum log det-like terms; returns +inf outside.
  double Value(const Eigen::VectorXd& h, double s, double u, double sigma,
               double t_weight) const {
    if (!(s > 0.0)) return kInfinity;
    double value = -t_weight * u - std::log(s);
    for (int i = 0; i < k_; ++i) {
      const ContactFrame& f = model_.frame(i);
      const double* x = h.data() + 4 * i;
      const double w = x[kNormalSlot] - u;
      if (!(w > 0.0)) return kInfinity;
      if (f.model == ContactModel::kFrictionless) {
        value -= std::log(w);
      } else {
        const double d = w * w - sigma * sigma * TangentialSq(f, x);
        if (!(d > 0.0)) return kInfinity;
        value -= std::log(d);
      }
      if (f.max_normal_force > 0.0) {
        const double q = f.max_normal_force * s - x[kNormalSlot];
        if (!(q > 0.0)) return kInfinity;
        value -= std::log(q);
      }
    }
    return value;
  }

  void Derivatives(const Eigen::VectorXd& h, double s, double u, double sigma,
                   double t_weight, Eigen::VectorXd* g,
                   std::vector<Eigen::Matrix4d>* blocks, Eigen::MatrixXd* c,
                   Eigen::Matrix2d* e, Eigen::Vector2d* gg) const {
    g->setZero(4 * k_);
    blocks->assign(k_, Eigen::Matrix4d::Identity());
    c->setZero(4 * k_, 2);
    e->setZero();
    gg->setZero();
    (*gg)[kU] = -t_weight;
    (*gg)[kS] = -1.0 / s;
    (*e)(kS, kS) = 1.0 / (s * s);
    for (int i = 0; i < k_; ++i) {
      const ContactFrame& f = model_.frame(i);
      const double* x = h.data() + 4 * i;
      double* gi = g->data() + 4 * i;
      Eigen::Matrix4d& hb = (*blocks)[i];
      const double w = x[kNormalSlot] - u;
      const int a = kNormalSlot;
      double l_w, l_ww;
      if (f.model == ContactModel::kFrictionless) {
        l_w = 1.0 / w;
        l_ww = -1.0 / (w * w);
        hb(a, a) = -l_ww;
      } else {
        const double d = w * w - sigma * sigma * TangentialSq(f, x);
        l_w = 2.0 * w / d;
        l_ww = 2.0 / d - 4.0 * w * w / (d * d);
        hb(a, a) = -l_ww;
        const int slots[3] = {0, 1, 3};
        double kappa[4] = {sigma * f.alpha, sigma * f.alpha, 0.0,
                           sigma * f.beta};
        for (int j : slots) {
          if (!f.active[j]) continue;
          const double vj = kappa[j] * x[j];
          gi[j] = 2.0 * vj / d * kappa[j];  // -L_v * kappa
          const double l_wv = 4.0 * w * vj / (d * d);
          hb(a, j) = hb(j, a) = -l_wv * kappa[j];
          (*c)(4 * i + j, kU) = l_wv * kappa[j];
          for (int l : slots) {
            if (!f.active[l]) continue;
            const double vl = kappa[l] * x[l];
            const double l_vv =
                (j == l ? -2.0 / d : 0.0) - 4.0 * vj * vl / (d * d);
            hb(j, l) = -l_vv * kappa[j] * kappa[l];
          }
        }
      }
      gi[a] += -l_w;
      (*gg)[kU] += l_w;
      (*c)(4 * i + a, kU) += l_ww;
      (*e)(kU, kU) += -l_ww;
      if (f.max_normal_force > 0.0) {
        const double q = f.max_normal_force * s - x[a];
        gi[a] += 1.0 / q;
        (*gg)[kS] += -f.max_normal_force / q;
        hb(a, a) += 1.0 / (q * q);
        (*c)(4 * i + a, kS) += -f.max_normal_force / (q * q);
        (*e)(kS, kS) += f.max_normal_force * f.max_normal_force / (q * q);
      }
    }
  }

  // Maximises u for the margin t (sigma = 1 / (1 - t)). With stop_on_positive
  // it returns as soon as an iterate has u > 0. A stage's gap certifies
  // u* < 0 only from a centred point.
  PhaseOneResult Run(Eigen::VectorXd h, double s, double sigma,
                     bool stop_on_positive, bool quick = false) const {
    PhaseOneResult r;
    // quick: a search for any u > 0 that starts on the slacks' scale (the
    // mean normal force of the normalised h): u that far below the smallest
    // eigenvalue, the barrier weight where the barrier's pull on u (degree /
    // scale) balances the objective's; 2-3 steps instead of ~25 from u - 1
    // and weight 1. Its point is less central: the Dinkelbach climb keeps
    // the long path from weight 1, whose optimum each climb step needs.
    double scale = 1.0, t_start = 1.0;
    if (quick) {
      scale = 0.0;
      for (int i = 0; i < k_; ++i) scale += h[4 * i + kNormalSlot];
      scale = std::max(scale / k_, 1e-12);
      t_start = degree_ / scale;
    }
    double u = MinEigenvalue(h, sigma) - scale;
    Eigen::VectorXd g;
    std::vector<Eigen::Matrix4d> blocks;
    Eigen::MatrixXd c;
    Eigen::Matrix2d e;
    Eigen::Vector2d gg;
    BlockKktStep step;
    BlockKktSolver solver;
    for (double t_weight = t_start; t_weight < 1e13; t_weight *= 10.0) {
      bool centred = false;  // the gap below bounds u* only on the central path
      for (int inner = 0; inner < 60; ++inner) {
        Derivatives(h, s, u, sigma, t_weight, &g, &blocks, &c, &e, &gg);
        BlockKktProblem p;
        p.blocks = &blocks;
        p.gradient = &g;
        p.coupling = &c;
        Eigen::MatrixXd e_dyn = e;
        Eigen::VectorXd gg_dyn = gg;
        p.global_hessian = &e_dyn;
        p.global_gradient = &gg_dyn;
        p.rows = &rows_;
        p.global_rows = &global_rows_;
        if (!solver.Solve(p, &step)) break;
        ++r.steps;
        if (step.decrement_squared < kCentred) {
          centred = true;
          break;
        }
        const double f0 = Value(h, s, u, sigma, t_weight);
        double alpha = 1.0;
        bool moved = false;
        for (int ls = 0; ls < 60; ++ls, alpha *= 0.5) {
          const Eigen::VectorXd hn = h + alpha * step.dh;
          const double sn = s + alpha * step.dg[kS];
          const double un = u + alpha * step.dg[kU];
          const double fn = Value(hn, sn, un, sigma, t_weight);
          if (fn <= f0 - 0.25 * alpha * step.decrement_squared) {
            h = hn, s = sn, u = un;
            moved = true;
            break;
          }
        }
        if (!moved) break;
        if (stop_on_positive && u > 0.0) {
          r.feasible = true;
          r.u = u, r.h = h, r.s = s;
          return r;
        }
      }
      const double gap = degree_ / t_weight;
      r.u = u, r.h = h, r.s = s;
      r.u_upper = u + gap;
      if (u > 0.0 && (stop_on_positive || gap < 1e-9 * std::max(1.0, u))) {
        r.feasible = true;
        return r;
      }
      if (centred && r.u_upper < 0.0) return r;  // certified: no force for this margin
    }
    r.feasible = u > 0.0;
    return r;
  }

  double MinEigenvalue(const Eigen::VectorXd& h, double sigma) const {
    double m = std::numeric_limits<double>::infinity();
    for (int i = 0; i < k_; ++i) {
      const double* x = h.data() + 4 * i;
      m = std::min(m, x[kNormalSlot] -
                          sigma * std::sqrt(TangentialSq(model_.frame(i), x)));
    }
    return m;
  }

 private:
  static constexpr double kInfinity = std::numeric_limits<double>::infinity();

  static double TangentialSq(const ContactFrame& f, const double* x) {
    double q = 0.0;
    if (f.active[0]) q += f.alpha * f.alpha * (x[0] * x[0] + x[1] * x[1]);
    if (f.active[3]) q += f.beta * f.beta * x[3] * x[3];
    return q;
  }

  const GraspModel& model_;
  int k_;
  Eigen::MatrixXd rows_, global_rows_;
  double degree_ = 0.0;
};

double Sigma(double t) { return 1.0 / (1.0 - t); }

}  // namespace

MaxMarginResult FindMaxMarginStart(const GraspModel& model,
                                   const Vector6d& external_wrench,
                                   double target, int max_steps, bool exact_best,
                                   bool feasibility_only) {
  MaxMarginResult result;
  const int n = model.size();
  const Vector6d rhs = -external_wrench;
  PhaseOne phase_one(model, rhs);

  // A strictly feasible homogenised point: f = -G^+ f_e plus internal normal
  // forces so that sum f3 is positive, then h = s f with sum h3 + s = 1.
  Eigen::VectorXd f = model.PseudoInverseApply(rhs);
  Eigen::VectorXd normals = Eigen::VectorXd::Zero(n);
  for (int i = 0; i < model.contact_count(); ++i) normals[4 * i + 2] = 1.0;
  const Eigen::VectorXd dir = model.ProjectToNullSpace(normals);
  const double push = dir.dot(normals);
  double sum_normal = f.dot(normals);
  if (sum_normal < 1.0 && push > 1e-12) {
    f += ((1.0 - sum_normal) / push) * dir;
    sum_normal = f.dot(normals);
  }
  if (!(sum_normal > -0.5)) {
    // The normal forces sum to a fixed non-positive value: some contact would
    // have to pull.
    result.best_is_negative = true;
    return result;
  }
  double s0 = 1.0 / (1.0 + sum_normal);
  Eigen::VectorXd h0 = s0 * f;
  for (int i = 0; i < model.contact_count(); ++i) {
    const double fmax = model.frame(i).max_normal_force;
    if (fmax > 0.0 && !(h0[4 * i + 2] < fmax * s0)) {
      // Start the barrier from inside the limit: more weight on s.
      s0 = std::max(s0, 2.0 * h0[4 * i + 2] / fmax);
    }
  }

  const auto margin_of = [&](const PhaseOneResult& r) {
    const Eigen::VectorXd rho = Margins(model, r.h / r.s);
    return rho.minCoeff();
  };

  // Dinkelbach from a margin t: while feasible, t <- min rho(h*).
  const auto climb = [&](double t, PhaseOneResult* last) {
    PhaseOneResult r = phase_one.Run(h0, s0, Sigma(t), false);
    result.iterations += r.steps;
    if (!r.feasible) return std::optional<double>();
    *last = r;
    for (int it = 0; it < 40; ++it) {
      const double next = std::min(margin_of(r), 0.999999);
      if (!(next > t + 1e-7)) break;
      t = next;
      PhaseOneResult rn = phase_one.Run(r.h, r.s, Sigma(t), false);
      result.iterations += rn.steps;
      if (!rn.feasible) break;
      r = rn;
      *last = r;
    }
    return std::optional<double>(std::max(t, margin_of(*last)));
  };

  PhaseOneResult last;
  std::optional<double> best;
  if (!exact_best) {
    // A start needs a force above the target, not the largest margin: stop
    // at the first iterate strictly inside the cones tightened to it. The
    // quality's certificate (feasibility_only) also runs the full
    // maximisation: either can miss a sliver just above the target.
    PhaseOneResult r = phase_one.Run(h0, s0, Sigma(target), true, true);
    result.iterations += r.steps;
    if (feasibility_only && !(r.feasible && margin_of(r) > target)) {
      r = phase_one.Run(h0, s0, Sigma(target), false);
      result.iterations += r.steps;
    }
    if (r.feasible && margin_of(r) > target) {
      last = r;
      best = margin_of(r);
      result.best_is_exact = false;
    }
  }
  if (!best && feasibility_only) return result;
  if (!best) best = climb(target, &last);
  if (!best) {
    // Unreachable: say how far one can get.
    std::optional<double> from_zero = target > 0.0 ? climb(0.0, &last)
                                                   : std::optional<double>();
    if (!from_zero) {
      result.best_is_negative = true;
      result.best_margin = 0.0;
      return result;
    }
    result.best_margin = *from_zero;
    // Within a few 1e-4 of the largest margin the barrier path started at
    // the target can stop short; the climb from 0 then ends above the
    // target, and its force is a start: a reachable target is never
    // refused.
    if (!(*from_zero > target) || !(Margins(model, last.h / last.s).minCoeff() > target)) {
      return result;
    }
    best = from_zero;
  }
  result.best_margin = *best;
  if (!(result.best_margin > target)) return result;

  // The least force along the segment from f_p = G^+ rhs (of the order of
  // the load) through the max-margin force f* = h / s whose margins all
  // reach m, halfway from the target to the best margin: f_p + lambda d,
  // d = f* - f_p an internal force, lambda in the interval where the
  // detector passes at m (it holds lambda = 1).
  const double m = target + 0.5 * (result.best_margin - target);
  result.start_margin = target + 0.25 * (result.best_margin - target);
  const Eigen::VectorXd fp = model.PseudoInverseApply(rhs);
  const Eigen::VectorXd d = model.ProjectToNullSpace(last.h / last.s - fp);
  const RayInterval ray = PassingInterval(model, fp, d, m, /*torsion_check=*/false);
  double lambda = 1.0;
  if (!ray.empty() && ray.lo <= 1.0 && ray.hi >= 1.0) {
    double push = 0.0;  // d(sum f3) / d lambda
    for (int i = 0; i < model.contact_count(); ++i) push += d[4 * i + kNormalSlot];
    // (f3 >= 0 bounds the interval wherever the sum of f3 decreases.)
    lambda = push >= 0.0 ? ray.lo : (std::isfinite(ray.hi) ? ray.hi : 1.0);
  }
  result.forces = fp + lambda * d;
  if (!(Margins(model, result.forces).minCoeff() > target)) result.forces = fp + d;
  // Put the force back exactly onto the equilibrium.
  result.forces -= model.PseudoInverseApply(model.Apply(result.forces) - rhs);
  result.found = Margins(model, result.forces).minCoeff() > target;
  if (!result.found) result.message = "max-margin start lost its margin";
  result.limit_reached = result.iterations > max_steps;
  return result;
}

// Certified to 1e-4: after the climb, a force with every margin 1e-4 above
// the best is looked for, and the climb goes on from it while one exists.
LargestMarginResult FindLargestMargin(const GraspModel& model,
                                      const Vector6d& external_wrench, int max_steps) {
  LargestMarginResult r;
  MaxMarginResult climb = FindMaxMarginStart(model, external_wrench, 0.0, max_steps, true);
  r.iterations += climb.iterations;
  double best = climb.best_margin;
  if (climb.best_is_negative) {
    // Below zero: the same search over cones widened to a margin of -1.
    climb = FindMaxMarginStart(model, external_wrench, -1.0, max_steps, true);
    r.iterations += climb.iterations;
    if (climb.best_is_negative || !climb.found) {
      r.margin = -1.0;
      return r;
    }
    best = climb.best_margin;
  }
  constexpr double kResolution = 1e-4;
  for (int round = 0; round < 20 && best + kResolution < 1.0; ++round) {
    const MaxMarginResult above = FindMaxMarginStart(model, external_wrench, best + kResolution,
                                                     max_steps, false, /*feasibility_only=*/true);
    r.iterations += above.iterations;
    if (!above.found) break;
    const MaxMarginResult again =
        FindMaxMarginStart(model, external_wrench, above.best_margin, max_steps, true);
    r.iterations += again.iterations;
    best = std::max({best, above.best_margin, again.best_margin});
  }
  r.margin = best;
  r.limit_reached = r.iterations > max_steps;
  return r;
}

}  // namespace grasp::internal

