#include "initial_values.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include "friction_cone.h"

namespace grasp::internal {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// Interval [lo, hi] of s >= 0; empty when lo > hi.
struct Interval {
  double lo = 0.0;
  double hi = kInf;
  bool empty() const { return lo > hi; }
  void Intersect(const Interval& o) {
    lo = std::max(lo, o.lo);
    hi = std::min(hi, o.hi);
  }
};

// {s >= 0 : c0 + c1 s >= 0}.
Interval Linear(double c0, double c1) {
  Interval r;
  if (c1 > 0.0) {
    r.lo = std::max(0.0, -c0 / c1);
  } else if (c1 < 0.0) {
    r.hi = -c0 / c1;
  } else if (c0 < 0.0) {
    r.lo = 1.0;
    r.hi = 0.0;
  }
  return r;
}

// {s in j : A s^2 + B s + C >= 0}, assuming (by convexity of the cone) that
// the answer is one interval.
Interval Quadratic(double a, double b, double c, Interval j) {
  if (j.empty()) return j;
  const double scale = std::max({std::abs(a), std::abs(b), std::abs(c), 1e-300});
  if (std::abs(a) <= 1e-14 * scale) {
    Interval r = Linear(c, b);
    r.Intersect(j);
    return r;
  }
  const double disc = b * b - 4.0 * a * c;
  if (disc < 0.0) {
    if (a > 0.0) return j;
    return Interval{1.0, 0.0};
  }
  const double sq = std::sqrt(disc);
  // Stable roots.
  const double qq = -0.5 * (b + std::copysign(sq, b));
  double r1 = qq / a, r2 = (qq != 0.0) ? c / qq : r1;
  if (r1 > r2) std::swap(r1, r2);
  if (a < 0.0) {
    Interval r{r1, r2};
    r.Intersect(j);
    return r;
  }
  Interval left{j.lo, std::min(j.hi, r1)};
  Interval right{std::max(j.lo, r2), j.hi};
  if (left.empty()) return right;
  if (right.empty()) return left;
  return (left.hi - left.lo >= right.hi - right.lo) ? left : right;
}

}  // namespace

PaperIteration::PaperIteration(const GraspModel& model, const Vector6d& external_wrench,
                               double epsilon, double delta0) {
  Reset(model, external_wrench, epsilon, delta0);
}

void PaperIteration::Reset(const GraspModel& model, const Vector6d& external_wrench, double epsilon,
                           double delta0) {
  model_ = &model;
  epsilon_ = epsilon;
  delta0_ = delta0;
  // -G^+ f_e and (I - G^+ G) [0, 0, 1, 0, ...], in place.
  particular_.setZero(model.size());
  model.SubtractPseudoInverse(external_wrench, &particular_);
  direction_.setZero(model.size());
  for (int i = 0; i < model.contact_count(); ++i) direction_[4 * i + 2] = 1.0;
  model.ProjectToNullSpace(&direction_);
}

Eigen::VectorXd PaperIteration::At(int c) const {
  Eigen::VectorXd f;
  At(c, &f);
  return f;
}

void PaperIteration::At(int c, Eigen::VectorXd* f) const {
  *f = particular_ + (std::pow(epsilon_, c) * delta0_) * direction_;
}

bool PaperIteration::Passes(const Eigen::VectorXd& f, double rho_d) const {
  for (int i = 0; i < model_->contact_count(); ++i) {
    const ContactFrame& fr = model_->frame(i);
    const Eigen::Vector4d fi = f.segment<4>(4 * i);
    if (!(fi[2] > 0.0)) return false;
    if (!(ContactMargin(fr, fi.data()) >= rho_d)) {
      return false;
    }
    if (fr.model == ContactModel::kSoftFinger &&
        !(std::abs(fi[3]) <= fr.torsional_friction * fi[2])) {
      return false;
    }
  }
  return true;
}

RayInterval PassingInterval(const GraspModel& model, const Eigen::VectorXd& av,
                            const Eigen::VectorXd& hv, double rho_d, bool torsion_check) {
  const double c_cone = 1.0 - rho_d;
  Interval all;
  for (int i = 0; i < model.contact_count() && !all.empty(); ++i) {
    const ContactFrame& fr = model.frame(i);
    const double* a = av.data() + 4 * i;
    const double* h = hv.data() + 4 * i;
    Interval ci = Linear(a[2], h[2]);  // f3 >= 0 (strictness checked below)
    if (torsion_check && fr.model == ContactModel::kSoftFinger) {
      const double mt = fr.torsional_friction;
      ci.Intersect(Linear(mt * a[2] - a[3], mt * h[2] - h[3]));
      ci.Intersect(Linear(mt * a[2] + a[3], mt * h[2] + h[3]));
    }
    // (1 - rho_d) f3 >= ||v||, squared: A s^2 + B s + C >= 0.
    double u0[3] = {0, 0, 0}, u1[3] = {0, 0, 0};
    if (fr.model != ContactModel::kFrictionless) {
      u0[0] = fr.alpha * a[0], u1[0] = fr.alpha * h[0];
      u0[1] = fr.alpha * a[1], u1[1] = fr.alpha * h[1];
    }
    if (fr.model == ContactModel::kSoftFinger) {
      u0[2] = fr.beta * a[3], u1[2] = fr.beta * h[3];
    }
    const double c2 = c_cone * c_cone;
    double qa = c2 * h[2] * h[2], qb = 2.0 * c2 * a[2] * h[2], qc = c2 * a[2] * a[2];
    for (int j = 0; j < 3; ++j) {
      qa -= u1[j] * u1[j];
      qb -= 2.0 * u0[j] * u1[j];
      qc -= u0[j] * u0[j];
    }
    ci = Quadratic(qa, qb, qc, ci);
    all.Intersect(ci);
  }
  return {all.lo, all.hi};
}

std::optional<int> PaperIteration::FirstPassing(double rho_d) {
  const RayInterval all = PassingInterval(*model_, particular_, direction_, rho_d);
  if (all.empty() || !(all.hi > 0.0)) return std::nullopt;

  // First c >= 1 with eps^c delta0 >= lo, then confirm literally (rounding at
  // the interval ends may move the answer by one).
  const double log_eps = std::log(epsilon_);
  int c = 1;
  if (all.lo > delta0_ * epsilon_) {
    const double exact = std::log(all.lo / delta0_) / log_eps;
    if (!(exact < 1e7)) return std::nullopt;  // beyond any sensible count
    c = std::max(1, static_cast<int>(std::ceil(exact)));
  }
  const auto passes = [&](int count) {
    At(count, &trial_);
    return Passes(trial_, rho_d);
  };
  while (c > 1 && passes(c - 1)) --c;
  for (int tries = 0; tries < 4; ++tries, ++c) {
    if (passes(c)) return c;
  }
  return std::nullopt;
}

}  // namespace grasp::internal
