#include "max_margin.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <optional>
#include <sstream>
#include <vector>

#include "block_kkt.h"
#include "dual_certificate.h"
#include "friction_cone.h"
#include "initial_values.h"
#include "log_sum.h"

namespace grasp::internal {
namespace {

constexpr int kS = 0;  // global variable indices
constexpr int kU = 1;
// Centring tolerance (lambda^2) of each barrier stage.
constexpr double kCentred = 1e-10;

// What the largest-margin path's end is for, which sets how fast its
// barrier weight grows after the first stage (LargestMarginPath).
enum class PathEnd {
  // The quality's: the probes certify from wherever it got. Where none
  // decides, the quality is the climbs' lower bound, which moves with it:
  // of the 328 uncertified at both 100x and 1e4x on certified_qualities'
  // seeds 11-15, 15 came out more than 1e-4 lower at 1e4x (by up to
  // 1.3e-3) and 8 higher; starting the climbs from the 100x path's end
  // too changed that to 14 and 9.
  kProbed,
  kStated,  // the max-margin start's: its margin is the best stated
};

struct PhaseOneResult {
  bool feasible = false;           // found u > 0
  bool proved_infeasible = false;  // a centred point's gap shows u* < 0
  double u = -std::numeric_limits<double>::infinity();
  double u_upper = std::numeric_limits<double>::infinity();
  Eigen::VectorXd h;
  double s = 0.0;
  int steps = 0;
};

// One barrier Newton system of the phase-I shape (4x4 blocks in h, two
// globals, G's rows and the normalisation), with its buffers kept from one
// Newton step to the next (and, in PhaseOne, from one search to the next).
struct BarrierSystem {
  Eigen::VectorXd g;  // gradient in h
  std::vector<Eigen::Matrix4d> blocks;
  Eigen::MatrixXd c;  // coupling of h to the globals
  // Per block, C's last column as rho H e_n + eps e_n (BlockKktProblem).
  std::vector<Eigen::Vector2d> last_coupling;
  Eigen::Matrix2d e;   // the globals' Hessian
  Eigen::Vector2d gg;  // the globals' gradient
  BlockKktStep step;

  // The step, with `damp` added to the second global's curvature; false
  // when the system is singular. A damp other than 0 retries the last
  // system solved (the same blocks, coupling and rows).
  bool Solve(const Eigen::MatrixXd& rows, const Eigen::MatrixXd& global_rows, double damp = 0.0) {
    e_dynamic_ = e;
    e_dynamic_(1, 1) += damp;
    gg_dynamic_ = gg;
    BlockKktProblem p;
    p.blocks = &blocks;
    p.gradient = &g;
    p.coupling = &c;
    p.last_coupling = &last_coupling;
    p.global_hessian = &e_dynamic_;
    p.global_gradient = &gg_dynamic_;
    p.rows = &rows;
    p.global_rows = &global_rows;
    // A damped retry changes only e: the blocks' elimination is kept.
    return solver_.Solve(p, &step, /*same_blocks=*/damp != 0.0);
  }
  // The step's directional derivative g . dh + gg . dg.
  double Slope() const { return g.dot(step.dh) + gg.dot(step.dg); }

 private:
  Eigen::MatrixXd e_dynamic_;  // the solver takes dynamic matrices
  Eigen::VectorXd gg_dynamic_;
  BlockKktSolver solver_;
};

// The phase-I's Newton system and line-search trial point, kept per thread
// from one search to the next, so that repeated qualities and max-margin
// starts allocate them once per grasp size. Searches never nest or
// interleave on a thread (each Run and LargestMarginPath ends before
// another begins, and each starts from a full solve), so the PhaseOnes of
// one thread share them.
struct PhaseOneBuffers {
  BarrierSystem system;
  Eigen::VectorXd trial;
};

thread_local std::unique_ptr<PhaseOneBuffers> thread_buffers;

PhaseOneBuffers& ThreadPhaseOneBuffers() {
  if (!thread_buffers) thread_buffers = std::make_unique<PhaseOneBuffers>();
  return *thread_buffers;
}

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
  double Value(const Eigen::VectorXd& h, double s, double u, double sigma, double t_weight) const {
    if (!(s > 0.0) || !(s < kInfinity)) return kInfinity;
    LogSum logs;
    logs.Add(s);
    for (int i = 0; i < k_; ++i) {
      const ContactFrame& f = model_.frame(i);
      const double* x = h.data() + 4 * i;
      const double w = x[kNormalSlot] - u;
      if (!(w > 0.0) || !(w < kInfinity)) return kInfinity;
      if (f.model == ContactModel::kFrictionless) {
        logs.Add(w);
      } else {
        const double d = w * w - sigma * sigma * TangentialSq(f, x);
        if (!(d > 0.0) || !(d < kInfinity)) return kInfinity;
        logs.Add(d);
      }
      if (f.max_normal_force > 0.0) {
        const double q = f.max_normal_force * s - x[kNormalSlot];
        if (!(q > 0.0)) return kInfinity;
        logs.Add(q);
      }
    }
    return -t_weight * u - logs.Value();
  }

  // (u enters each block through w = h3 - u only: C's u column is
  // -H e_n, plus the limit's curvature, which does not couple to u.)
  void Derivatives(const Eigen::VectorXd& h, double s, double u, double sigma, double t_weight,
                   Eigen::VectorXd* g, std::vector<Eigen::Matrix4d>* blocks, Eigen::MatrixXd* c,
                   Eigen::Matrix2d* e, Eigen::Vector2d* gg,
                   std::vector<Eigen::Vector2d>* last_coupling) const {
    g->setZero(4 * k_);
    blocks->assign(k_, Eigen::Matrix4d::Identity());
    last_coupling->assign(k_, Eigen::Vector2d(-1.0, 0.0));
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
        double kappa[4] = {sigma * f.alpha, sigma * f.alpha, 0.0, sigma * f.beta};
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
            const double l_vv = (j == l ? -2.0 / d : 0.0) - 4.0 * vj * vl / (d * d);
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
        (*last_coupling)[i][1] = 1.0 / (q * q);
        (*c)(4 * i + a, kS) += -f.max_normal_force / (q * q);
        (*e)(kS, kS) += f.max_normal_force * f.max_normal_force / (q * q);
      }
    }
  }

  // Maximises u for the margin t (sigma = 1 / (1 - t)). With stop_on_positive
  // it returns as soon as an iterate has u > 0. A stage's gap certifies
  // u* < 0 only from a centred point.
  PhaseOneResult Run(Eigen::VectorXd h, double s, double sigma, bool stop_on_positive,
                     bool quick = false) {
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
    BarrierSystem& sys = buffers_.system;
    Eigen::VectorXd& hn = buffers_.trial;
    bool singular = false;
    for (double t_weight = t_start; t_weight < 1e13 && !singular; t_weight *= 10.0) {
      bool centred = false;  // the gap below bounds u* only on the central path
      // The barrier's value at (h, s, u), once known at this weight: the
      // line search's last accepted trial.
      std::optional<double> value;
      for (int inner = 0; inner < 60; ++inner) {
        Derivatives(h, s, u, sigma, t_weight, &sys.g, &sys.blocks, &sys.c, &sys.e, &sys.gg,
                    &sys.last_coupling);
        // The Hessian does not depend on the weight: a system singular here
        // is singular at every later weight, and the point no longer moves.
        if (!sys.Solve(rows_, global_rows_)) {
          singular = true;
          break;
        }
        const BlockKktStep& step = sys.step;
        ++r.steps;
        if (step.decrement_squared < kCentred) {
          centred = true;
          break;
        }
        if (!value) value = Value(h, s, u, sigma, t_weight);
        double alpha = 1.0;
        bool moved = false;
        for (int ls = 0; ls < 60; ++ls, alpha *= 0.5) {
          hn = h + alpha * step.dh;
          const double sn = s + alpha * step.dg[kS];
          const double un = u + alpha * step.dg[kU];
          const double fn = Value(hn, sn, un, sigma, t_weight);
          if (fn <= *value - 0.25 * alpha * step.decrement_squared) {
            h.swap(hn), s = sn, u = un, value = fn;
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
      if (centred && r.u_upper < 0.0) {  // certified: no force for this margin
        r.proved_infeasible = true;
        return r;
      }
    }
    r.feasible = u > 0.0;
    return r;
  }

  // The largest margin directly: minimise t kappa + B(h, s, kappa) with
  // B = -log s - sum log(kappa^2 h3^2 - |v|^2) (- log h3 for frictionless
  // contacts, - log(f_max s - h3) for limits), kappa = 1 - margin a global
  // variable beside s. B is not jointly convex (kappa h3 is bilinear), but
  // it is in h for fixed kappa and its kappa-kappa curvature is positive;
  // Newton with a line search follows t up to 1e-9 of gap, or until its
  // systems lose their digits (typically at 1e-4..1e-5: the probes of
  // dual_certificate.h finish from there). h must have every h3 > 0.
  // `use` sets the weight's growth per stage after the first.
  // Returns the final (h, s, kappa).
  struct PathPoint {
    Eigen::VectorXd h;
    double s = 0.0, kappa = 0.0;
    int steps = 0;
    bool ok = false;
    // The dual point of the last centred stage whose multipliers give one
    // (KeepDualPoint; nullopt: none did).
    std::optional<PathDualPoint> dual;
  };
  PathPoint LargestMarginPath(Eigen::VectorXd h, double s, PathEnd use) {
    PathPoint r;
    double kappa = 0.0;
    for (int i = 0; i < k_; ++i) {
      const double* x = h.data() + 4 * i;
      if (!(x[kNormalSlot] > 0.0)) return r;
      kappa = std::max(kappa, std::sqrt(TangentialSq(model_.frame(i), x)) / x[kNormalSlot]);
    }
    kappa = 1.05 * kappa + 1e-3;
    BarrierSystem& sys = buffers_.system;
    const BlockKktStep& step = sys.step;
    Eigen::VectorXd& hn = buffers_.trial;
    bool stop = false;
    // From a gap of a tenth of kappa (~30 % fewer steps than from the full
    // gap), then 100x per stage, where the end is the margin stated.
    // Past the first centring the systems lose their digits within a stage
    // or two (286 of phase_ratios' 300 paths ended so), so where probes
    // finish, one long push of 1e4x is the cheapest way: instructions for
    // those 300 qualities 196 M at 100x, 183 M at 1e3x, 175 M at 1e4x,
    // 185 M at 1e5x, and 3.9-4.9 % fewer than 100x on 6 600 other random
    // grasps. Its end is further from the largest margin, though: as the
    // best stated by the max-margin starts of 2 x 2 000 random grasps
    // (tests/bench/start_bests, seeds 3 and 4) it is 1.1e-4 lower on
    // average, and 4 % of them over 1e-3 lower, than at 100x.
    const double growth = use == PathEnd::kProbed ? 1e4 : 100.0;
    for (double t_weight = 10.0 * degree_ / std::max(kappa, 1e-3); !stop; t_weight *= growth) {
      std::optional<double> value;  // ValueK at (h, s, kappa), as in Run
      for (int inner = 0; inner < 50; ++inner) {
        DerivativesK(h, s, kappa, t_weight, &sys.g, &sys.blocks, &sys.c, &sys.e, &sys.gg,
                     &sys.last_coupling);
        bool solved = false;
        // Where the bilinear coupling makes the system indefinite, more
        // kappa-kappa curvature restores a descent step: once its own size.
        // (Tried from 1e-4 of it up by 100x to 1e4 of it, on phase_ratios'
        // grasps: 1e-4 and 1e-2 gave a step in 61 of 2 513 tries, 1x in 911
        // of 1 197, 1e2 and 1e4 in none of 476, and each try is a solve.)
        const double curvature = std::abs(sys.e(1, 1)) + 1e-300;
        for (const double damp : {0.0, curvature}) {
          solved = sys.Solve(rows_, global_rows_, damp) && step.decrement_squared > 0.0 &&
                   sys.Slope() < 0.0;
          if (solved) break;
        }
        // Deep on the path the system loses its digits: the point so far
        // is the answer (the caller certifies it).
        if (!solved) {
          stop = true;
          break;
        }
        ++r.steps;
        if (step.decrement_squared < 1e-3) {
          KeepDualPoint(step.nu, kappa, &r);
          break;
        }
        if (!value) value = ValueK(h, s, kappa, t_weight);
        double alpha = 1.0;
        bool moved = false;
        for (int ls = 0; ls < 60; ++ls, alpha *= 0.5) {
          hn = h + alpha * step.dh;
          const double sn = s + alpha * step.dg[kS];
          const double kn = kappa + alpha * step.dg[1];
          const double fn = ValueK(hn, sn, kn, t_weight);
          if (fn <= *value + 0.25 * alpha * sys.Slope()) {
            h.swap(hn), s = sn, kappa = kn, value = fn;
            moved = true;
            break;
          }
        }
        if (!moved) break;
      }
      if (degree_ / t_weight < 1e-9 || t_weight > 1e15) break;
    }
    r.h = std::move(h), r.s = s, r.kappa = kappa, r.ok = true;
    return r;
  }

  // At a centred point the multipliers nu of the rows [G; e3^T] (the
  // normalisation) have G_i^T nu_G + nu_6 e3 = -g_i (less the remaining
  // step's H dh + C dg), the barrier's -gradient, inside the dual cone of
  // K_kappa, and -r . nu_G + nu_6 = 1 / s (less ds / s^2): y' = nu_G and
  // u' = -nu_6 scaled by 1 / (-r . nu_G), a dual point on the probes' plane
  // r . y = -1. (Limits would add their own terms; the probes take none.)
  void KeepDualPoint(const Eigen::VectorXd& nu, double kappa, PathPoint* r) const {
    if (nu.size() != 7) return;
    // global_rows_' s column is (-r, 1): its head . nu_G is -r . nu_G.
    const double c = global_rows_.col(kS).head<6>().dot(nu.head<6>());
    if (!(c > 0.0) || !std::isfinite(c)) return;
    r->dual = PathDualPoint{nu.head<6>() / c, -nu[6] / c, 1.0 - kappa};
  }

  double MinEigenvalue(const Eigen::VectorXd& h, double sigma) const {
    double m = std::numeric_limits<double>::infinity();
    for (int i = 0; i < k_; ++i) {
      const double* x = h.data() + 4 * i;
      m = std::min(m, x[kNormalSlot] - sigma * std::sqrt(TangentialSq(model_.frame(i), x)));
    }
    return m;
  }

 private:
  static constexpr double kInfinity = std::numeric_limits<double>::infinity();

  double ValueK(const Eigen::VectorXd& h, double s, double kappa, double t_weight) const {
    if (!(s > 0.0) || !(s < kInfinity) || !(kappa > 0.0)) return kInfinity;
    LogSum logs;
    logs.Add(s);
    for (int i = 0; i < k_; ++i) {
      const ContactFrame& f = model_.frame(i);
      const double* x = h.data() + 4 * i;
      const double a = x[kNormalSlot];
      if (!(a > 0.0) || !(a < kInfinity)) return kInfinity;
      if (f.model == ContactModel::kFrictionless) {
        logs.Add(a);
      } else {
        const double d = kappa * kappa * a * a - TangentialSq(f, x);
        if (!(d > 0.0) || !(d < kInfinity)) return kInfinity;
        logs.Add(d);
      }
      if (f.max_normal_force > 0.0) {
        const double q = f.max_normal_force * s - a;
        if (!(q > 0.0)) return kInfinity;
        logs.Add(q);
      }
    }
    return t_weight * kappa - logs.Value();
  }

  // Gradient and Hessian of ValueK: blocks in h, coupling to (s, kappa),
  // and the 2x2 global part. (kappa enters each block through kappa h3
  // only: C's kappa column is (h3 / kappa) H e_n - 2 kappa h3 / d e_n, less
  // the limit's curvature, which does not couple to kappa.)
  void DerivativesK(const Eigen::VectorXd& h, double s, double kappa, double t_weight,
                    Eigen::VectorXd* g, std::vector<Eigen::Matrix4d>* blocks, Eigen::MatrixXd* c,
                    Eigen::Matrix2d* e, Eigen::Vector2d* gg,
                    std::vector<Eigen::Vector2d>* last_coupling) const {
    constexpr int kK = 1;
    g->setZero(4 * k_);
    blocks->assign(k_, Eigen::Matrix4d::Identity());
    last_coupling->assign(k_, Eigen::Vector2d::Zero());
    c->setZero(4 * k_, 2);
    e->setZero();
    (*gg)[kK] = t_weight;
    (*gg)[kS] = -1.0 / s;
    (*e)(kS, kS) = 1.0 / (s * s);
    const int a_slot = kNormalSlot;
    for (int i = 0; i < k_; ++i) {
      const ContactFrame& f = model_.frame(i);
      const double* x = h.data() + 4 * i;
      double* gi = g->data() + 4 * i;
      Eigen::Matrix4d& hb = (*blocks)[i];
      const double a = x[a_slot];
      if (f.model == ContactModel::kFrictionless) {
        gi[a_slot] = -1.0 / a;
        hb(a_slot, a_slot) = 1.0 / (a * a);
      } else {
        const double k2 = kappa * kappa;
        const double d = k2 * a * a - TangentialSq(f, x);
        const double id = 1.0 / d, id2 = id * id;
        gi[a_slot] = -2.0 * k2 * a * id;
        hb(a_slot, a_slot) = -2.0 * k2 * id + 4.0 * k2 * k2 * a * a * id2;
        (*gg)[kK] += -2.0 * kappa * a * a * id;
        (*e)(kK, kK) += -2.0 * a * a * id + 4.0 * k2 * a * a * a * a * id2;
        (*c)(4 * i + a_slot, kK) = -4.0 * kappa * a * id + 4.0 * kappa * k2 * a * a * a * id2;
        (*last_coupling)[i] = Eigen::Vector2d(a / kappa, -2.0 * kappa * a * id);
        const double factor[4] = {f.alpha, f.alpha, 0.0, f.beta};
        const int slots[3] = {0, 1, 3};
        for (int j : slots) {
          if (!f.active[j]) continue;
          const double vj = factor[j] * x[j];
          gi[j] = 2.0 * vj * id * factor[j];
          hb(a_slot, j) = hb(j, a_slot) = -4.0 * k2 * a * vj * id2 * factor[j];
          (*c)(4 * i + j, kK) = -4.0 * kappa * a * a * vj * id2 * factor[j];
          for (int l : slots) {
            if (!f.active[l]) continue;
            const double vl = factor[l] * x[l];
            hb(j, l) = ((j == l ? 2.0 * id : 0.0) + 4.0 * vj * vl * id2) * factor[j] * factor[l];
          }
        }
      }
      if (f.max_normal_force > 0.0) {
        const double q = f.max_normal_force * s - a;
        gi[a_slot] += 1.0 / q;
        (*gg)[kS] += -f.max_normal_force / q;
        hb(a_slot, a_slot) += 1.0 / (q * q);
        (*last_coupling)[i][1] -= (*last_coupling)[i][0] / (q * q);
        (*c)(4 * i + a_slot, kS) += -f.max_normal_force / (q * q);
        (*e)(kS, kS) += f.max_normal_force * f.max_normal_force / (q * q);
      }
    }
  }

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
  // The constructing thread's Newton system and trial point, shared with
  // its other PhaseOnes. Hence the searches are not const: a PhaseOne
  // serves one search at a time, on the thread that made it.
  PhaseOneBuffers& buffers_ = ThreadPhaseOneBuffers();
};

double Sigma(double t) { return 1.0 / (1.0 - t); }

// A strictly feasible homogenised point: f = -G^+ f_e plus internal normal
// forces so that sum f3 is positive, then h = s f with sum h3 + s = 1. False
// when the normal forces sum to a fixed non-positive value (some contact
// would have to pull).
bool HomogenisedStart(const GraspModel& model, const Vector6d& rhs, Eigen::VectorXd* h0,
                      double* s0) {
  const int n = model.size();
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
  if (!(sum_normal > -0.5)) return false;
  *s0 = 1.0 / (1.0 + sum_normal);
  *h0 = *s0 * f;
  for (int i = 0; i < model.contact_count(); ++i) {
    const double fmax = model.frame(i).max_normal_force;
    if (fmax > 0.0 && !((*h0)[4 * i + 2] < fmax * *s0)) {
      // Start the barrier from inside the limit: more weight on s.
      *s0 = std::max(*s0, 2.0 * (*h0)[4 * i + 2] / fmax);
    }
  }
  return true;
}

// The largest margin's barrier path (LargestMarginPath), started from any
// force pressing at every contact: margins above -1, by the quick search
// and then the full one. *pressing is false where no such force was found,
// and *none_proved (optional) then says whether the search proved none exists.
PhaseOne::PathPoint PathFromAPressingForce(PhaseOne& phase_one, const Eigen::VectorXd& h0,
                                           double s0, PathEnd use, bool* pressing, int* steps,
                                           bool* none_proved = nullptr) {
  PhaseOneResult any = phase_one.Run(h0, s0, Sigma(-1.0), true, true);
  *steps += any.steps;
  if (!any.feasible) {
    any = phase_one.Run(h0, s0, Sigma(-1.0), false);
    *steps += any.steps;
  }
  *pressing = any.feasible;
  if (none_proved != nullptr) *none_proved = !any.feasible && any.proved_infeasible;
  if (!any.feasible) return {};
  PhaseOne::PathPoint end = phase_one.LargestMarginPath(any.h, any.s, use);
  *steps += end.steps;
  return end;
}

// A trail for a probe after the path, from the path's dual point (empty
// where the path has none).
ProbeTrail TrailFromThePath(const GraspModel& model, const Vector6d& rhs,
                            const PhaseOne::PathPoint& end) {
  if (!end.dual) return {};
  return TrailFromDualPoint(model, rhs, end.dual->margin, end.dual->y, end.dual->u);
}

}  // namespace

namespace {

// The start from a force f* whose margins reach result->best_margin (>
// target): the least force along the segment from f_p = G^+ rhs (of the
// order of the load) through f* whose margins all reach m, halfway from the
// target to the best margin: f_p + lambda d, d = f* - f_p an internal force,
// lambda in the interval where the detector passes at m (it holds
// lambda = 1).
void PlaceTheStart(const GraspModel& model, const Vector6d& rhs, double target,
                   const Eigen::VectorXd& f_star, MaxMarginResult* result) {
  const double m = target + 0.5 * (result->best_margin - target);
  result->start_margin = target + 0.25 * (result->best_margin - target);
  const Eigen::VectorXd fp = model.PseudoInverseApply(rhs);
  const Eigen::VectorXd d = model.ProjectToNullSpace(f_star - fp);
  const RayInterval ray = PassingInterval(model, fp, d, m, /*torsion_check=*/false);
  double lambda = 1.0;
  if (!ray.empty() && ray.lo <= 1.0 && ray.hi >= 1.0) {
    double push = 0.0;  // d(sum f3) / d lambda
    for (int i = 0; i < model.contact_count(); ++i) push += d[4 * i + kNormalSlot];
    // (f3 >= 0 bounds the interval wherever the sum of f3 decreases.)
    lambda = push >= 0.0 ? ray.lo : (std::isfinite(ray.hi) ? ray.hi : 1.0);
  }
  result->forces = fp + lambda * d;
  if (!(MinMargin(model, result->forces) > target)) result->forces = fp + d;
  model.PutOntoEquilibrium(rhs, &result->forces);
  result->found = MinMargin(model, result->forces) > target;
  if (!result->found) result->message = "max-margin start lost its margin";
}

// The refusal from a quality already computed for this wrench, where its
// proof decides: no force has every margin above the quality + 1e-4, so a
// target above that is refused, stating the quality (the start's own search
// would state its path's best, a lower bound a few percent short at times).
// Not without a proof: a quality the primal search ended (phase I failing
// once at quality + 1e-4) can be low, and a reachable target was refused
// (RandomCases(400, 5)[221]: quality 0.76871, a floor 5e-4 above it
// solved); the start's own search decides those. Not where the target lies
// within the quality's 1e-4 either. (Its witness as the start's far end was
// tried too: Newton then took 9-41 steps where it took 5-17.)
bool RefuseByTheQuality(double target, const LargestMarginResult& known, MaxMarginResult* result) {
  if (!known.proof || known.limit_reached || !(known.margin + kQualityResolution < target)) {
    return false;
  }
  if (known.margin + kQualityResolution < 0.0) {
    result->best_is_negative = true;
  } else if (known.margin >= 0.0) {
    result->best_margin = known.margin;
    result->best_is_the_quality = true;
  } else {
    return false;  // within 1e-4 of 0: whether a force is inside every cone is open
  }
  result->refusal_proved = true;
  return true;
}

}  // namespace

MaxMarginResult FindMaxMarginStart(const GraspModel& model, const Vector6d& external_wrench,
                                   double target, int max_steps, bool exact_best,
                                   bool feasibility_only, const LargestMarginResult* known) {
  MaxMarginResult result;
  const Vector6d rhs = -external_wrench;
  if (known != nullptr && !feasibility_only && RefuseByTheQuality(target, *known, &result)) {
    return result;
  }
  PhaseOne phase_one(model, rhs);

  Eigen::VectorXd h0;
  double s0 = 0.0;
  if (!HomogenisedStart(model, rhs, &h0, &s0)) {
    result.best_is_negative = true;
    return result;
  }

  const auto margin_of = [&](const PhaseOneResult& r) { return MinMargin(model, r.h / r.s); };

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

  // The largest margin by the barrier path; its end becomes *last.
  // The path's dual point, for a probe at the target after the path (see
  // FindLargestMargin's first probe).
  ProbeTrail path_dual;
  const auto path_to_the_best = [&](PhaseOneResult* last) -> std::optional<double> {
    bool pressing = false;
    PhaseOne::PathPoint end =
        PathFromAPressingForce(phase_one, h0, s0, PathEnd::kStated, &pressing, &result.iterations);
    if (!end.ok) return std::nullopt;
    path_dual = TrailFromThePath(model, rhs, end);
    last->h = std::move(end.h);
    last->s = end.s;
    return margin_of(*last);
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
      r = phase_one.Run(h0, s0, Sigma(target), false, true);
      result.iterations += r.steps;
    }
    if (r.feasible && margin_of(r) > target) {
      last = r;
      best = margin_of(r);
      result.best_is_exact = false;
    }
  }
  if (!best && feasibility_only) return result;
  // One probe at the target (six variables): a force becomes the start
  // (into `last`), a proof stands behind a refusal. Run once, and once more
  // from the path's dual point where it was undecided and the path has run
  // since: where contacts squeeze the object a cold probe stays undecided.
  std::optional<MarginProbe::Outcome> target_probe;
  double target_reached = 0.0;
  Vector6d target_proof = Vector6d::Zero();
  bool dual_start_tried = false;
  const auto probe_target = [&]() {
    const bool from_the_path = !dual_start_tried && !path_dual.points.empty();
    if (!target_probe || (*target_probe == MarginProbe::Outcome::kUndecided && from_the_path)) {
      dual_start_tried = dual_start_tried || from_the_path;
      MarginProbe probe =
          from_the_path ? ProbeMarginFromTrail(model, rhs, target, &result.iterations, &path_dual,
                                               /*retry_cold=*/!target_probe)
                        : ProbeMargin(model, rhs, target, &result.iterations);
      target_probe = probe.outcome;
      if (probe.outcome == MarginProbe::Outcome::kUnreachable) target_proof = probe.y;
      if (probe.outcome == MarginProbe::Outcome::kReached) {
        last.h = std::move(probe.forces);
        last.s = 1.0;
        target_reached = probe.reached_margin;
      }
    }
    return *target_probe;
  };
  const auto proved = [&] { return target_probe == MarginProbe::Outcome::kUnreachable; };
  // A force above the target into `last` (its margin into target_reached):
  // the probe's, or where it is undecided the quality's witness
  // (report_quality), a force known to reach it.
  const auto reach_the_target = [&] {
    if (probe_target() == MarginProbe::Outcome::kReached) return true;
    if (proved() || known == nullptr || known->witness.size() != model.size()) return false;
    const double reached = MinMargin(model, known->witness);
    if (!(reached > target)) return false;
    last.h = known->witness;
    last.s = 1.0;
    target_reached = reached;
    return true;
  };
  // Before the full phase-I maximisation (30-50 steps of the 4k-variable
  // system): a proof sends the search straight to the largest margin.
  if (!best && !exact_best && probe_target() == MarginProbe::Outcome::kReached) {
    best = target_reached;
    result.best_is_exact = false;
  }
  if (!best && !proved()) best = climb(target, &last);
  // After a proof at the target: whether one also covers margin 0, so that
  // no force lies inside every cone (the target's own proof, or one more
  // probe at 0). Where the target's probe was undecided, so would this be.
  const auto nothing_inside_the_cones = [&] {
    if (!proved()) return false;
    if (ProvedMargin(model, rhs, target_proof) <= 0.0) return true;
    return ProbeMargin(model, rhs, 0.0, &result.iterations).outcome ==
           MarginProbe::Outcome::kUnreachable;
  };
  if (!best && target > 0.0 && nothing_inside_the_cones()) {
    // The path and the climb from 0 below would only confirm it (~40
    // steps of the 4k-variable system).
    result.best_is_negative = true;
    result.refusal_proved = true;
    return result;
  }
  if (!best) {
    // Unreachable: say how far one can get.
    std::optional<double> from_zero;
    if (target > 0.0) {
      from_zero = path_to_the_best(&last);
      if (!from_zero || !(*from_zero > 0.0)) from_zero = climb(0.0, &last);
    }
    if (!from_zero) {
      result.best_is_negative = true;
      result.best_margin = 0.0;
      result.refusal_proved = proved();
      return result;
    }
    result.best_margin = *from_zero;
    // Within a few 1e-4 of the largest margin the barrier path started at
    // the target can stop short; the climb from 0 then ends above the
    // target, and its force is a start. Where the path also stops short, a
    // probe at the target decides (from the path's dual point where a cold
    // one was undecided): a proof stands behind the refusal, a force is the
    // start; where it stays undecided, the quality's witness when known. A
    // refusal without a proof (refusal_proved false) is one where neither
    // reached the target.
    if (!(*from_zero > target) || !(MinMargin(model, last.h / last.s) > target)) {
      const bool reached = reach_the_target();
      result.refusal_proved = proved();
      if (!reached) return result;
      result.best_margin = target_reached;
      from_zero = target_reached;
    }
    best = from_zero;
  }
  result.best_margin = *best;
  if (!(result.best_margin > target)) return result;
  PlaceTheStart(model, rhs, target, last.h / last.s, &result);
  // Within ~1e-4 of the largest margin the search's force can lose its
  // margin to the projection onto the equilibrium; a probe's force at the
  // target is projected and measured already.
  if (!result.found && reach_the_target()) {
    result.message.clear();
    PlaceTheStart(model, rhs, target, last.h / last.s, &result);
  }
  result.limit_reached = result.iterations > max_steps;
  return result;
}

std::optional<PathDualPoint> LargestMarginPathDualPoint(const GraspModel& model,
                                                        const Vector6d& external_wrench) {
  const Vector6d rhs = -external_wrench;
  PhaseOne phase_one(model, rhs);
  Eigen::VectorXd h0;
  double s0 = 0.0;
  if (!HomogenisedStart(model, rhs, &h0, &s0)) return std::nullopt;
  bool pressing = false;
  int steps = 0;
  return PathFromAPressingForce(phase_one, h0, s0, PathEnd::kProbed, &pressing, &steps).dual;
}

// The barrier path's best (Dinkelbach climbs where the path fails), then
// probes at best + 1e-4: each ends with a proof (done) or a force above it
// (the new best). Where no probe decides, the primal search for a force
// 1e-4 above the best, and the climb goes on from it while one exists.
LargestMarginResult FindLargestMargin(const GraspModel& model, const Vector6d& external_wrench,
                                      int max_steps) {
  LargestMarginResult r;
  const Vector6d rhs = -external_wrench;
  PhaseOne phase_one(model, rhs);
  Eigen::VectorXd h0;
  double s0 = 0.0;
  std::optional<double> path_best;
  ProbeTrail trail;  // each probe starts where the last one's stages allow
  // Where the searches found no force pressing at every contact: -1 ("-1
  // and below"), certified by the phase-I's proof that none exists, or
  // else by a probe's that no force has every margin above -1 + 1e-4. A
  // force that probe finds instead is the quality (a lower bound).
  const auto minus_one = [&] {
    r.margin = -1.0;
    if (!r.none_pressing_proved) {
      MarginProbe probe = ProbeMargin(model, rhs, -1.0 + kQualityResolution, &r.iterations);
      if (probe.outcome == MarginProbe::Outcome::kUnreachable) r.proof = probe.y;
      if (probe.outcome == MarginProbe::Outcome::kReached) {
        r.margin = probe.reached_margin;
        r.witness = std::move(probe.forces);
      }
    }
    r.limit_reached = r.iterations > max_steps;
    return r;
  };
  if (HomogenisedStart(model, rhs, &h0, &s0)) {
    bool pressing = false;
    const PhaseOne::PathPoint end = PathFromAPressingForce(
        phase_one, h0, s0, PathEnd::kProbed, &pressing, &r.iterations, &r.none_pressing_proved);
    if (!pressing) return minus_one();          // none found pressing at every contact
    trail = TrailFromThePath(model, rhs, end);  // the first probe starts there
    if (end.ok) {
      r.witness = end.h / end.s;
      model.PutOntoEquilibrium(rhs, &r.witness);
      path_best = MinMargin(model, r.witness);
    }
  }
  double best = -1.0;
  if (path_best) {
    best = std::max(-1.0, *path_best);
    if (*path_best < -1.0) r.witness.resize(0);  // its margin is not the answer's
  } else {
    // The path failed (a system it could not solve): Dinkelbach climbs.
    MaxMarginResult climb = FindMaxMarginStart(model, external_wrench, 0.0, max_steps, true);
    r.iterations += climb.iterations;
    best = climb.best_margin;
    if (climb.best_is_negative) {
      // Below zero: the same search over cones widened to a margin of -1.
      climb = FindMaxMarginStart(model, external_wrench, -1.0, max_steps, true);
      r.iterations += climb.iterations;
      if (climb.best_is_negative || !climb.found) return minus_one();
      best = climb.best_margin;
    }
  }
  const auto done = [&](double margin) {
    r.margin = margin;
    r.limit_reached = r.iterations > max_steps;
    return r;
  };
  // Probes gallop up from the best (steps growing 4x while forces are
  // found), then bisect between the best force and the lowest margin a
  // proof covers.
  double proved = 1.0, reach = kQualityResolution;
  std::optional<double> retry;  // a margin to probe after an undecided probe
  int undecided = 0;
  for (int round = 0; round < 40 && best + kQualityResolution < std::min(proved, 1.0); ++round) {
    const double m = std::min(best + reach, 0.5 * (best + proved));
    const double probed = retry ? *retry : std::max(m, best + kQualityResolution);
    retry.reset();
    MarginProbe probe = ProbeMarginFromTrail(model, rhs, probed, &r.iterations, &trail);
    if (probe.outcome == MarginProbe::Outcome::kUnreachable) {
      // The tightest proof is the one the certificate rests on.
      const double covered = std::min(probed, ProvedMargin(model, rhs, probe.y));
      if (covered < proved) proved = covered, r.proof = probe.y;
      undecided = 0;
      continue;
    }
    if (probe.outcome != MarginProbe::Outcome::kReached) {
      // Undecided bands are mostly narrow (near the largest margin, a ~1e-7
      // band was seen): a proof just below best + 1e-4 still ends the
      // search. Where they are not, a cold probe 1e-3 above the best (where
      // no proof covers it yet) may still find a force, and the search goes
      // on from it (on certified_qualities' seeds 11-15, 30 uncertified
      // qualities came out higher by over 1e-4, by up to 1.4e-3, none
      // lower; one of phase_ratios' by 2.8e-3, and one hard-finger side
      // grasp's by 2.1e-3). `undecided` counts undecided probes in a row.
      const double far = best + 10.0 * kQualityResolution;
      if (++undecided > 3 || (undecided == 3 && !(far < proved))) break;
      retry = undecided == 3 ? far : best + kQualityResolution * (undecided == 1 ? 0.7 : 0.4);
      if (undecided == 3) trail = ProbeTrail{};  // cold
      continue;
    }
    best = probe.reached_margin;
    r.witness = std::move(probe.forces);
    reach *= 4.0;
    undecided = 0;
  }
  if (proved <= best + kQualityResolution) return done(best);
  r.proof.reset();
  for (int round = 0; round < 20 && best + kQualityResolution < 1.0; ++round) {
    const MaxMarginResult above =
        FindMaxMarginStart(model, external_wrench, best + kQualityResolution, max_steps, false,
                           /*feasibility_only=*/true);
    r.iterations += above.iterations;
    if (!above.found) break;
    const MaxMarginResult again =
        FindMaxMarginStart(model, external_wrench, above.best_margin, max_steps, true);
    r.iterations += again.iterations;
    // (A search that found nothing above its target says best_is_negative,
    // with 0 for best_margin: no margin of any force.)
    best = std::max({best, above.best_margin, again.best_is_negative ? -1.0 : again.best_margin});
    r.witness.resize(0);  // the climbs keep their force to themselves
  }
  return done(best);
}

void DropThreadPhaseOneBuffers() {
  (void)thread_buffers.release();  // leaked on purpose: destroying them could free twice
}

}  // namespace grasp::internal
