#include "dual_certificate.h"

#include <Eigen/Cholesky>
#include <Eigen/Householder>
#include <Eigen/QR>
#include <cmath>
#include <limits>
#include <vector>

#include "friction_cone.h"
#include "log_sum.h"
#include "small_ldlt.h"

namespace grasp::internal {
namespace {

using Vector5d = Eigen::Matrix<double, 5, 1>;
using Matrix6d = Eigen::Matrix<double, 6, 6>;

constexpr double kInfinity = std::numeric_limits<double>::infinity();
constexpr int kTangentSlots[3] = {0, 1, 3};

// The weights of the dual cone's axis-free part for one contact:
// (1 - m) / alpha on the tangential slots, (1 - m) / beta on the torsion,
// 0 where the slot is inactive (its force is zero, so its z is free).
Eigen::Vector4d DualWeights(const ContactFrame& f, double kappa) {
  Eigen::Vector4d w = Eigen::Vector4d::Zero();
  if (f.model == ContactModel::kFrictionless) return w;
  if (f.active[0]) w[0] = w[1] = kappa / f.alpha;
  if (f.active[3]) w[3] = kappa / f.beta;
  return w;
}

// One contact's dual-cone barrier in x = (v, u): z = a x + c, with
// axis = z3 - u and the weighted tangential part t = w .* z.
struct ContactTerm {
  Eigen::Matrix<double, 4, 5> a;  // dz / dv
  Eigen::Vector4d c;              // z at v = 0
  Eigen::Vector4d w;
  bool frictionless = false;
  // d q / d x by slot, q = (w .* z_t, axis) (columns w_j (a_j, 0) on the
  // tangential slots, 0 where inactive; (a_3, -1) on the normal slot), and
  // the part of the barrier's Hessian that does not depend on x:
  // sum_j l_j l_j^T - l_3 l_3^T (l_3 l_3^T for frictionless contacts).
  Eigen::Matrix<double, 6, 4> l = Eigen::Matrix<double, 6, 4>::Zero();
  Matrix6d fixed_curvature = Matrix6d::Zero();
};

class DualPhaseOne {
 public:
  DualPhaseOne(const GraspModel& model, const Vector6d& rhs, double kappa) {
    const Vector6d r = model.ScaleRows(rhs);
    // y = y0 + N v spans the plane r . y = -1: y0 = -r / |r|^2, N an
    // orthonormal basis of r's complement.
    const Eigen::HouseholderQR<Vector6d> qr(r);
    const Matrix6d q = qr.householderQ();
    n_ = q.rightCols<5>();
    y0_ = -r / r.squaredNorm();
    const auto& g = model.scaled_matrix();
    terms_.resize(model.contact_count());
    for (int i = 0; i < model.contact_count(); ++i) {
      const auto gi = g.middleCols<4>(4 * i);
      ContactTerm& t = terms_[i];
      t.a = gi.transpose() * n_;
      t.c = gi.transpose() * y0_;
      t.frictionless = model.frame(i).model == ContactModel::kFrictionless;
      t.w = DualWeights(model.frame(i), kappa);
      degree_ += t.frictionless ? 1.0 : 2.0;
      for (int j : kTangentSlots) t.l.col(j).head<5>() = t.w[j] * t.a.row(j).transpose();
      t.l.col(kNormalSlot).head<5>() = t.a.row(kNormalSlot).transpose();
      t.l(5, kNormalSlot) = -1.0;
      const auto axis_row = t.l.col(kNormalSlot);
      t.fixed_curvature = axis_row * axis_row.transpose();
      if (!t.frictionless) {
        t.fixed_curvature = -t.fixed_curvature;
        for (int j : kTangentSlots) t.fixed_curvature += t.l.col(j) * t.l.col(j).transpose();
      }
    }
  }

  Vector6d Y(const Vector5d& v) const { return y0_ + n_ * v; }
  // v of a y on the plane r . y = -1.
  Vector5d V(const Vector6d& y) const { return n_.transpose() * (y - y0_); }

  // The slacks' scale at v: the mean |z3| over the contacts, or the mean
  // |z| where the sum of the |z3| is below 0.1 of the sum of the |z|. At
  // v = 0 (y along the load) z3_i = n_i . y_f + (p_i x n_i) . y_t, which
  // vanishes where the load is a force no normal has a component along: a
  // cylinder held from its side under its weight. There the mean |z3| (0,
  // or ~1e-8 of |z| for a load tilted 1e-8) made the start's weight too
  // large for any step.
  // (Below 0.1: cold probes on such grasps, their load tilted 0..1e-2,
  // decided 162 of 162 at every tilt; below 1e-9, none from a tilt of
  // 1e-8, 77 at 1e-2.)
  double SlackScale(const Vector5d& v) const {
    double axes = 0.0, norms = 0.0;
    for (const ContactTerm& t : terms_) {
      const Eigen::Vector4d z = t.a * v + t.c;
      axes += std::abs(z[kNormalSlot]);
      norms += z.norm();
    }
    const double count = static_cast<double>(terms_.size());
    return axes >= 0.1 * norms ? axes / count : norms / count;
  }

  // The smallest axis slack min_i (z3 - |w .* z_t|) at v (u = 0).
  double SmallestSlack(const Vector5d& v) const {
    double m = kInfinity;
    for (const ContactTerm& t : terms_) {
      const Eigen::Vector4d z = t.a * v + t.c;
      m = std::min(m, z[kNormalSlot] - Tangential(t, z));
    }
    return m;
  }

  // Barrier -T u - sum log(axis^2 - |t|^2) (- log axis, frictionless);
  // +inf outside.
  double Value(const Vector5d& v, double u, double weight) const {
    LogSum logs;
    for (const ContactTerm& t : terms_) {
      const Eigen::Vector4d z = t.a * v + t.c;
      const double axis = z[kNormalSlot] - u;
      if (!(axis > 0.0)) return kInfinity;
      const double d = t.frictionless ? axis : axis * axis - TangentialSq(t, z);
      if (!(d > 0.0) || !(d < kInfinity)) return kInfinity;
      logs.Add(d);
    }
    return -weight * u - logs.Value();
  }

  // Gradient and Hessian of Value in (v, u). Per contact, with q as in
  // ContactTerm: -log(axis) for frictionless contacts; otherwise -log(d),
  // d = axis^2 - |q_t|^2, whose q-gradient is -dd / d, dd = (-2 q_t,
  // 2 axis), and q-Hessian diag(2, .., 2, -2) / d + dd dd^T / d^2: in x,
  // grad -(l dd) / d and Hessian (2 / d) fixed_curvature + (l dd)(l dd)^T / d^2.
  void Derivatives(const Vector5d& v, double u, double weight, Vector6d* grad,
                   Matrix6d* hess) const {
    grad->setZero();
    hess->setZero();
    (*grad)[5] = -weight;
    for (const ContactTerm& t : terms_) {
      const Eigen::Vector4d z = t.a * v + t.c;
      const double axis = z[kNormalSlot] - u;
      if (t.frictionless) {
        *grad -= t.l.col(kNormalSlot) / axis;
        hess->noalias() += t.fixed_curvature / (axis * axis);
        continue;
      }
      Eigen::Vector4d dd;
      for (int j : kTangentSlots) dd[j] = -2.0 * t.w[j] * z[j];  // -2 q_j
      dd[kNormalSlot] = 2.0 * axis;
      const double d = axis * axis - TangentialSq(t, z);
      const Vector6d lg = t.l * dd;
      *grad -= lg / d;
      hess->noalias() += (2.0 / d) * t.fixed_curvature + lg * lg.transpose() / (d * d);
    }
  }

  // The primal force the barrier's point yields: f_i = -grad_z phi_i / T,
  // inside K_m whatever the point; it balances lambda r at the centre.
  void PrimalForce(const Vector5d& v, double u, double weight, Eigen::VectorXd* f) const {
    f->setZero(4 * static_cast<int>(terms_.size()));
    for (size_t i = 0; i < terms_.size(); ++i) {
      const ContactTerm& t = terms_[i];
      const Eigen::Vector4d z = t.a * v + t.c;
      const double axis = z[kNormalSlot] - u;
      double* fi = f->data() + 4 * i;
      if (t.frictionless) {
        fi[kNormalSlot] = 1.0 / (axis * weight);
        continue;
      }
      const double scale = 2.0 / ((axis * axis - TangentialSq(t, z)) * weight);
      for (int j : kTangentSlots) fi[j] = -scale * t.w[j] * t.w[j] * z[j];
      fi[kNormalSlot] = scale * axis;
    }
  }

  double degree() const { return degree_; }

 private:
  static double TangentialSq(const ContactTerm& t, const Eigen::Vector4d& z) {
    return t.w.cwiseProduct(z).squaredNorm();  // w is 0 on the normal slot
  }
  static double Tangential(const ContactTerm& t, const Eigen::Vector4d& z) {
    return std::sqrt(TangentialSq(t, z));  // 0 for frictionless contacts (w = 0)
  }

  Eigen::Matrix<double, 6, 5> n_;
  Vector6d y0_;
  std::vector<ContactTerm> terms_;
  double degree_ = 0.0;
};

}  // namespace

double ProvedMargin(const GraspModel& model, const Vector6d& rhs, const Vector6d& y) {
  const auto& g = model.scaled_matrix();
  double lowest = -1.0;
  for (int i = 0; i < model.contact_count(); ++i) {
    const Eigen::Vector4d z = g.middleCols<4>(4 * i).transpose() * y;
    // (1 - m) |D^-1 z_t| <= z3 with the weights at 1 - m = 1.
    const Eigen::Vector4d w = DualWeights(model.frame(i), 1.0);
    const double tangential = w.cwiseProduct(z).norm();
    if (!(z[kNormalSlot] > 0.0)) return 1.0;
    if (tangential > 0.0) lowest = std::max(lowest, 1.0 - z[kNormalSlot] / tangential);
  }
  // Nudged up so that the exact check passes at the value itself.
  lowest += 1e-9;
  return lowest < 1.0 && CertifiesUnreachable(model, rhs, lowest, y) ? lowest : 1.0;
}

bool CertifiesUnreachable(const GraspModel& model, const Vector6d& rhs, double margin,
                          const Vector6d& y) {
  const Vector6d r = model.ScaleRows(rhs);
  // r . y < 0 beyond its own rounding; margins in (-1, 1) (at -1 a force
  // with f3 <= 0 and no tangential part has margin -1 outside every cone).
  if (!(r.dot(y) < -1e-12 * r.norm() * y.norm()) || !(margin < 1.0 && margin > -1.0)) {
    return false;
  }
  const double kappa = 1.0 - margin;
  const auto& g = model.scaled_matrix();
  for (int i = 0; i < model.contact_count(); ++i) {
    const Eigen::Vector4d z = g.middleCols<4>(4 * i).transpose() * y;
    const double tangential = DualWeights(model.frame(i), kappa).cwiseProduct(z).norm();
    // Inside the closed dual cone with room for the rounding of G^T y.
    const double room = 1e-12 * (std::abs(z[kNormalSlot]) + tangential);
    if (!(z[kNormalSlot] - tangential > room)) return false;
  }
  return true;
}

namespace {

// A stage's centring tolerance (lambda^2).
constexpr double kCentredEnough = 1e-2;
// A trail point's barrier gap against the margins' difference (on the
// slacks' scale) that lets a new probe start there: 1, the deepest such
// point (10 and 3 left more steps: 12 400 and 11 700 against 11 300 on
// phase_ratios' grasps; a start too deep is caught by the caller's retry).
constexpr double kTrailRoom = 1.0;

}  // namespace

ProbeTrail TrailFromDualPoint(const GraspModel& model, const Vector6d& rhs, double margin,
                              const Vector6d& y, double u) {
  ProbeTrail trail;
  trail.margin = margin;
  if (!(margin < 1.0 && margin > -1.0) || !y.allFinite()) return trail;
  const DualPhaseOne phase(model, rhs, 1.0 - margin);
  const Vector5d v = phase.V(y);
  const double below = phase.SmallestSlack(v) - u;
  if (!(below > 0.0) || !std::isfinite(below)) return trail;
  const double deepest = phase.degree() / below;
  for (int j = 4; j >= 0; --j) trail.points.push_back({v, deepest * std::pow(10.0, -j)});
  return trail;
}

MarginProbe ProbeMargin(const GraspModel& model, const Vector6d& rhs, double margin, int* steps,
                        ProbeTrail* trail) {
  MarginProbe probe;
  // The last probe's trail is read below; from here on the trail is this
  // probe's (empty where it returns before its first stage).
  ProbeTrail last;
  if (trail != nullptr) {
    last = std::move(*trail);
    *trail = ProbeTrail{};
    trail->margin = margin;
  }
  if (!(margin < 1.0 && margin > -1.0) || !(model.ScaleRows(rhs).squaredNorm() > 0.0)) {
    return probe;
  }
  for (const ContactFrame& f : model.frames()) {
    if (f.max_normal_force > 0.0) return probe;
    if (f.model == ContactModel::kFrictionless) continue;
    if (!(f.alpha > 0.0) || (f.active[3] && !(f.beta > 0.0))) return probe;
  }
  const DualPhaseOne phase(model, rhs, 1.0 - margin);
  Vector5d v = Vector5d::Zero();
  // Start on the slacks' scale: u that far below the smallest slack, the
  // barrier weight where its pull on u (degree / scale) balances T.
  const double scale = std::max(phase.SlackScale(v), 1e-300);
  double u = phase.SmallestSlack(v) - scale;
  double first_weight = phase.degree() / scale;
  std::vector<ProbeTrail::Point> passed;  // this probe's trail
  if (trail != nullptr) {
    // The deepest point of the last probe whose stage's gap (degree / T, on
    // the slacks' scale) is at least kTrailRoom times the margins'
    // difference; its u is taken anew, as far below the smallest slack as
    // the gap (the new margin's cones differ).
    const double room = kTrailRoom * std::abs(margin - last.margin) * scale;
    for (const ProbeTrail::Point& p : last.points) {
      if (!(phase.degree() / p.weight >= room)) break;
      const double slack = phase.SmallestSlack(p.v);
      if (!std::isfinite(slack)) break;
      v = p.v;
      first_weight = p.weight;
      u = slack - phase.degree() / p.weight;
      passed.push_back(p);
    }
    // Only a trail's cold first point is no deeper than a cold start. This
    // probe's trail begins with the first point taken, or with its own cold
    // start where it took none.
    trail->started_deeper = passed.size() > (last.starts_cold ? 1u : 0u);
    trail->starts_cold = passed.empty() || last.starts_cold;
    if (!passed.empty()) passed.pop_back();  // recorded again as its stage starts
  }
  // Every return below leaves this probe's trail behind.
  struct TrailKeeper {
    ProbeTrail* trail;
    std::vector<ProbeTrail::Point>* passed;
    ~TrailKeeper() {
      if (trail != nullptr) trail->points.swap(*passed);
    }
  } keeper{trail, &passed};

  // A force from the point: scaled onto the load, put back exactly onto the
  // equilibrium, then its margins measured.
  Eigen::VectorXd f;
  const Vector6d r = model.ScaleRows(rhs);
  const double g_norm = model.scaled_matrix().norm();
  const auto try_force = [&](double weight) {
    phase.PrimalForce(v, u, weight, &f);
    const double lambda = r.dot(model.scaled_matrix() * f) / r.squaredNorm();
    if (!(lambda > 0.0)) return false;
    f /= lambda;
    model.PutOntoEquilibrium(rhs, &f);
    // Forces far above the load balance it only to their own rounding: the
    // imbalance may be 1e-9 of the load, or 1e-14 of G f's terms.
    const Vector6d residual = model.ScaleRows(model.Apply(f) - rhs);
    const double terms = g_norm * f.norm();
    if (!(residual.norm() <= std::max(1e-9 * r.norm(), 1e-14 * terms))) return false;
    const double reached = MinMargin(model, f);
    if (!(reached > margin)) return false;
    probe.outcome = MarginProbe::Outcome::kReached;
    probe.forces = f;
    probe.reached_margin = reached;
    return true;
  };

  Vector6d grad, dx;
  Matrix6d hess;
  SmallLdlt<6> ldlt;  // unpivoted: the cheap factorisation, nearly always enough
  double value = 0.0, value_weight = -1.0;  // Value at (v, u) and its weight
  // One damped Newton step on the barrier at `weight`; false when none
  // can be taken. *decrement_sq is the step's lambda^2 (0: at the centre).
  const auto newton_step = [&](double weight, double* decrement_sq) {
    phase.Derivatives(v, u, weight, &grad, &hess);
    if (ldlt.Compute(hess)) {
      dx = -ldlt.Solve(grad);
    } else {
      // Positive definite in exact arithmetic, but not always to working
      // precision (pivots 1e-16..1e-19 of the largest, at weights ~30-4e3):
      // Eigen's pivoting LDLT still gives a usable step there.
      const Eigen::LDLT<Matrix6d> pivoted(hess);
      if (pivoted.info() != Eigen::Success) return false;
      dx = -pivoted.solve(grad);
    }
    if (!dx.allFinite()) return false;
    ++*steps;
    *decrement_sq = -grad.dot(dx);
    if (!(*decrement_sq > 0.0)) {
      *decrement_sq = 0.0;
      return true;
    }
    // The value at (v, u) is the last accepted trial's, at this weight.
    if (weight != value_weight) value = phase.Value(v, u, weight), value_weight = weight;
    double alpha = 1.0;
    for (int ls = 0; ls < 60; ++ls, alpha *= 0.5) {
      const Vector5d vn = v + alpha * dx.head<5>();
      const double un = u + alpha * dx[5];
      const double fn = phase.Value(vn, un, weight);
      if (fn <= value - 0.25 * alpha * *decrement_sq) {
        v = vn, u = un, value = fn;
        return true;
      }
    }
    return false;
  };

  int stages_without_proof = 0;
  // A probe that can decide does so in tens of steps; where the barrier is
  // unbounded (contacts squeezing among themselves) stages never centre.
  const int step_limit = *steps + 150;
  for (double weight = first_weight; weight < 1e14 / scale; weight *= 10.0) {
    bool centred = false;
    if (trail != nullptr) passed.push_back({v, weight});
    if (*steps > step_limit) return probe;
    for (int inner = 0; inner < 50; ++inner) {
      double decrement_sq = 0.0;
      if (!newton_step(weight, &decrement_sq)) return probe;
      if (u > 0.0) {
        probe.y = phase.Y(v);
        if (CertifiesUnreachable(model, rhs, margin, probe.y)) {
          probe.outcome = MarginProbe::Outcome::kUnreachable;
        }
        return probe;
      }
      // Centred enough for the next stage at lambda ~ 0.1: the stage's
      // outcome needs no more (a proof is any iterate with u > 0, checked
      // exactly; a force is taken after the polish below), and each stage
      // saves its last two or three quadratic steps (1e-10 before: 19 350
      // against 15 289 probe steps on phase_ratios' 300 grasps).
      if (decrement_sq < kCentredEnough) {
        centred = true;
        break;
      }
    }
    // From a centred point, u* <= u + degree / T (at lambda ~ 0.1 nearly so:
    // a guide to what to try next, never a claim): no proof exists, and the
    // point's force balances a multiple lambda ~ -u* of the load. That
    // multiple can be small (forces far above the load), so the centre is
    // first polished until the force's imbalance is far below it.
    if (!centred || !(u + phase.degree() / weight < 0.0)) {
      if (try_force(weight)) return probe;
      continue;
    }
    // The centre's force first: it often has the margin already, and the
    // polish below costs up to six steps.
    if (try_force(weight)) return probe;
    for (int polish = 0; polish < 6; ++polish) {
      double decrement_sq = 0.0;
      if (!newton_step(weight, &decrement_sq) || decrement_sq < 1e-28) break;
    }
    if (try_force(weight)) return probe;
    if (++stages_without_proof == 3) return probe;
  }
  return probe;
}

MarginProbe ProbeMarginFromTrail(const GraspModel& model, const Vector6d& rhs, double margin,
                                 int* steps, ProbeTrail* trail, bool retry_cold) {
  MarginProbe probe = ProbeMargin(model, rhs, margin, steps, trail);
  if (retry_cold && trail->started_deeper && probe.outcome == MarginProbe::Outcome::kUndecided) {
    trail->points.clear();  // the same probe from its first stage
    probe = ProbeMargin(model, rhs, margin, steps, trail);
  }
  return probe;
}

}  // namespace grasp::internal
