#include "friction_cone.h"

#include <Eigen/LU>
#include <algorithm>
#include <cmath>
#include <limits>

#include "grasp/core/solver.h"

namespace grasp {

namespace {

// rho of eq. (4) from eq. (2)'s factors: alpha^2 = 1/mu (paper) or 1/mu^2
// (Coulomb), beta likewise.
double MarginFromFactors(double alpha, double beta, const double* f) {
  const double q = alpha * alpha * (f[0] * f[0] + f[1] * f[1]) + beta * beta * f[3] * f[3];
  const double lambda = f[2] - std::sqrt(q);  // eq. (3)
  if (f[2] > 0.0) return lambda / f[2];       // eq. (4)
  if (f[2] < 0.0) return lambda / -f[2];      // <= -1: never mistaken for safe
  return q > 0.0 ? -std::numeric_limits<double>::infinity() : -1.0;
}

}  // namespace

namespace internal {

double ConeFactor(FrictionConvention convention, double coefficient) {
  return convention == FrictionConvention::kPaper ? std::sqrt(1.0 / coefficient)
                                                  : 1.0 / coefficient;
}

}  // namespace internal

double SafetyMargin(ContactModel model, FrictionConvention convention, double friction,
                    double torsional_friction, const Eigen::Vector4d& f) {
  const double alpha =
      model == ContactModel::kFrictionless ? 0.0 : internal::ConeFactor(convention, friction);
  const double beta = model == ContactModel::kSoftFinger
                          ? internal::ConeFactor(convention, torsional_friction)
                          : 0.0;
  return MarginFromFactors(alpha, beta, f.data());
}

namespace internal {

ConeSet::ConeSet(const GraspModel& model, const SolverOptions& options, double sigma) {
  Reset(model, options, sigma);
}

void ConeSet::Reset(const GraspModel& model, const SolverOptions& options, double sigma) {
  sigma_ = sigma;
  log_barrier_ = 0.0;
  const int k = model.contact_count();
  blocks_.resize(k);
  for (int i = 0; i < k; ++i) {
    const ContactFrame& f = model.frame(i);
    ConeBlock& b = blocks_[i];
    b.active = f.active;
    b.real_row = {f.active[0], f.active[1], f.active[3], true};
    b.scale = Vector4(f.alpha * sigma, f.alpha * sigma, 0.0, f.beta * sigma);
    for (int s = 0; s < 4; ++s) {
      if (!f.active[s]) b.scale[s] = 0.0;
    }
    b.max_normal = f.max_normal_force;
    Vector4 wp = Vector4::Constant(options.force_weight);
    Vector4 wi = Vector4::Constant(options.barrier_weight.value_or(1e-3));
    if (!options.contact_weights.empty()) {
      wp = options.contact_weights[i].force;
      wi = options.contact_weights[i].barrier;
    }
    for (int r = 0; r < 4; ++r) {
      b.force_weight[r] = b.real_row[r] ? wp[r] : 0.0;
      b.barrier_weight[r] = b.real_row[r] ? wi[r] : 0.0;
    }
    b.linear = b.force_weight.sum();
  }
}

double ConeSet::Eigenvalue(int i, const double* f) const {
  const ConeBlock& b = blocks_[i];
  const double v0 = b.scale[0] * f[0], v1 = b.scale[1] * f[1], v3 = b.scale[3] * f[3];
  return f[kNormalSlot] - std::sqrt(v0 * v0 + v1 * v1 + v3 * v3);
}

bool ConeSet::StrictlyInside(const Eigen::VectorXd& x) const {
  for (int i = 0; i < contact_count(); ++i) {
    const double* f = x.data() + 4 * i;
    if (!(f[kNormalSlot] > 0.0) || !(Eigenvalue(i, f) > 0.0)) return false;
    const double fmax = blocks_[i].max_normal;
    if (fmax > 0.0 && !(f[kNormalSlot] < fmax)) return false;
  }
  return true;
}

Matrix4 ConeSet::BuildP(int i, const double* f) const {
  const ConeBlock& b = blocks_[i];
  Matrix4 p = Matrix4::Identity();
  for (int r = 0; r < 4; ++r) {
    if (b.real_row[r]) p(r, r) = f[kNormalSlot];
  }
  for (int s : {0, 1, 3}) {
    if (!b.active[s]) continue;
    const int row = kRowOfSlot[s];
    p(row, kLastRow) = p(kLastRow, row) = b.scale[s] * f[s];
  }
  return p;
}

Matrix4 ConeSet::InverseP(int i, const double* f) const {
  const ConeBlock& b = blocks_[i];
  const double a = f[kNormalSlot];
  // Off-diagonal column by row (padded rows have v = 0 and scale 0).
  const double v0 = b.scale[0] * f[0], v1 = b.scale[1] * f[1], v2 = b.scale[3] * f[3];
  const double nv = std::sqrt(v0 * v0 + v1 * v1 + v2 * v2);
  // d = a^2 - |v|^2, factored to keep its digits near the boundary.
  const double inv_a = 1.0 / a;
  const double inv_d = 1.0 / ((a - nv) * (a + nv));
  const double w = inv_a * inv_d;
  Matrix4 x;
  // The matrix, row by row.
  // clang-format off
  x << v0 * v0 * w, v0 * v1 * w, v0 * v2 * w, -v0 * inv_d,
       v1 * v0 * w, v1 * v1 * w, v1 * v2 * w, -v1 * inv_d,
       v2 * v0 * w, v2 * v1 * w, v2 * v2 * w, -v2 * inv_d,
       -v0 * inv_d, -v1 * inv_d, -v2 * inv_d, a * inv_d;
  // clang-format on
  // Diagonal: 1/a on real rows, 1 on padding.
  for (int r = 0; r < 3; ++r) x(r, r) += b.real_row[r] ? inv_a : 1.0;
  return x;
}

namespace {

// tr(W_i P^-1) of one arrow block P = [[a I, v], [v^T, a]] in closed form,
// and its derivatives in a and v. With d = a^2 - |v|^2:
//   P^-1 = [[I/a + v v^T/(a d), -v/d], [-v^T/d, a/d]], so
//   phi = W/a + S/(a d) + w_L a/d,  W = sum w_t, S = sum w_t v_t^2.
struct ArrowBarrier {
  double phi, d_a;
  Vector4 d_v;  // by P row (0..2 tangential rows)
};

[[gnu::always_inline]] inline ArrowBarrier Barrier(const ConeBlock& b, const double* f) {
  const double a = f[kNormalSlot];
  const Vector4 v(b.scale[0] * f[0], b.scale[1] * f[1], b.scale[3] * f[3], 0.0);
  // d carries relative error ~eps / rho either way (a - |v| loses the same
  // digits as a^2 - |v|^2), so no square root is spent on factoring it.
  const double d = a * a - v.squaredNorm();
  const Vector4& w = b.barrier_weight;
  const double wl = w[kLastRow];
  const double wt = w[0] + w[1] + w[2];
  const double s = w[0] * v[0] * v[0] + w[1] * v[1] * v[1] + w[2] * v[2] * v[2];
  const double inv_ad = 1.0 / (a * d);  // one division for both
  const double inv_a = d * inv_ad, inv_d = a * inv_ad;
  ArrowBarrier r;
  r.phi = wt * inv_a + s * inv_a * inv_d + wl * a * inv_d;
  r.d_a = -wt * inv_a * inv_a - s * (d + 2.0 * a * a) * inv_a * inv_a * inv_d * inv_d +
          wl * (d - 2.0 * a * a) * inv_d * inv_d;
  const double common = 2.0 * (s * inv_a + wl * a) * inv_d * inv_d;
  for (int t = 0; t < 3; ++t) r.d_v[t] = 2.0 * w[t] * v[t] * inv_a * inv_d + common * v[t];
  r.d_v[3] = 0.0;
  return r;
}

// The normal-force limit's 1x1 block: w / (f_max - f3) and its first two
// derivatives in f3 (all zero without a limit).
struct LimitBarrier {
  double value = 0.0, d1 = 0.0, d2 = 0.0;
};

LimitBarrier Limit(const ConeBlock& b, double f3) {
  LimitBarrier r;
  if (b.max_normal > 0.0) {
    const double w = b.barrier_weight[kLastRow];
    const double q = b.max_normal - f3;
    r.value = w / q;
    r.d1 = w / (q * q);
    r.d2 = 2.0 * w / (q * q * q);
  }
  return r;
}

// -log(a^2 - |v|^2) - log(f_max - a) of one contact: its value, and its
// derivatives in a (d_a, d_aa) and by P row in v (d_v, d_av, d_vv = d_vv_diag
// delta + d_vv_outer v v^T).
struct LogTerms {
  double value = 0.0, d_a = 0.0, d_aa = 0.0;
  Vector4 v = Vector4::Zero(), d_v = Vector4::Zero(), d_av = Vector4::Zero();
  double d_vv_diag = 0.0, d_vv_outer = 0.0;
};

LogTerms Logs(const ConeBlock& b, const double* f) {
  LogTerms r;
  const double a = f[kNormalSlot];
  const Vector4 v(b.scale[0] * f[0], b.scale[1] * f[1], b.scale[3] * f[3], 0.0);
  const double d = a * a - v.squaredNorm();
  const double inv_d = 1.0 / d;
  r.v = v;
  r.value = -std::log(d);
  r.d_a = -2.0 * a * inv_d;
  r.d_aa = -2.0 * inv_d + 4.0 * a * a * inv_d * inv_d;
  r.d_v = 2.0 * inv_d * v;
  r.d_av = -4.0 * a * inv_d * inv_d * v;
  r.d_vv_diag = 2.0 * inv_d;
  r.d_vv_outer = 4.0 * inv_d * inv_d;
  if (b.max_normal > 0.0) {
    const double q = b.max_normal - a;
    r.value -= std::log(q);
    r.d_a += 1.0 / q;
    r.d_aa += 1.0 / (q * q);
  }
  return r;
}

}  // namespace

double ConeSet::LogBarrierDegree() const {
  double degree = 0.0;
  for (const ConeBlock& b : blocks_) degree += b.max_normal > 0.0 ? 3.0 : 2.0;
  return degree;
}

double ConeSet::Cost(const Eigen::VectorXd& x) const {
  double psi = 0.0;
  for (int i = 0; i < contact_count(); ++i) {
    const ConeBlock& b = blocks_[i];
    const double* f = x.data() + 4 * i;
    psi += b.linear * f[kNormalSlot] + Barrier(b, f).phi;
    psi += Limit(b, f[kNormalSlot]).value;
    if (log_barrier_ > 0.0) psi += log_barrier_ * Logs(b, f).value;
  }
  return psi;
}

void ConeSet::Gradient(const Eigen::VectorXd& x, Eigen::VectorXd* gradient) const {
  gradient->setZero(x.size());
  for (int i = 0; i < contact_count(); ++i) {
    const ConeBlock& b = blocks_[i];
    const double* f = x.data() + 4 * i;
    const ArrowBarrier r = Barrier(b, f);
    double* g = gradient->data() + 4 * i;
    g[kNormalSlot] = b.linear + r.d_a;
    g[kNormalSlot] += Limit(b, f[kNormalSlot]).d1;
    for (int s : {0, 1, 3}) {
      if (b.active[s]) g[s] = b.scale[s] * r.d_v[kRowOfSlot[s]];
    }
    if (log_barrier_ > 0.0) {
      const LogTerms l = Logs(b, f);
      g[kNormalSlot] += log_barrier_ * l.d_a;
      for (int s : {0, 1, 3}) {
        if (b.active[s]) g[s] += log_barrier_ * b.scale[s] * l.d_v[kRowOfSlot[s]];
      }
    }
  }
}

double ConeSet::Derivatives(const Eigen::VectorXd& x, Eigen::VectorXd* gradient,
                            std::vector<Matrix4>* hessian) const {
  const int k = contact_count();
  gradient->setZero(x.size());
  hessian->resize(k);
  double psi = 0.0;
  for (int i = 0; i < k; ++i) {
    const ConeBlock& b = blocks_[i];
    const double* f = x.data() + 4 * i;
    // phi(a, v) = W/a + S u + w_L h with u = 1/(a d), h = a/d,
    // d = a^2 - N, N = |v|^2, S = sum w_t v_t^2 (see Barrier above).
    const double a = f[kNormalSlot];
    const double v[3] = {b.scale[0] * f[0], b.scale[1] * f[1], b.scale[3] * f[3]};
    const Vector4& w = b.barrier_weight;
    const double wl = w[kLastRow];
    const double wt = w[0] + w[1] + w[2];
    const double n = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
    const double s = w[0] * v[0] * v[0] + w[1] * v[1] * v[1] + w[2] * v[2] * v[2];
    const double d = a * a - n;
    const double u = 1.0 / (a * d);
    const double inv_a = d * u, inv_d = a * u;
    const double u2 = u * u, u3 = u2 * u;
    const double id2 = inv_d * inv_d, id3 = id2 * inv_d;
    const double u_a = -(3.0 * a * a - n) * u2;
    const double h_a = -(a * a + n) * id2;

    psi += b.linear * a + wt * inv_a + s * u + wl * a * inv_d;
    // By P row t (0..2) and a (index 3).
    Vector4 grad;
    Matrix4 hess = Matrix4::Zero();
    grad[3] = -wt * inv_a * inv_a + s * u_a + wl * h_a;
    hess(3, 3) = 2.0 * wt * inv_a * inv_a * inv_a +
                 s * (-6.0 * a * u2 + 2.0 * (3.0 * a * a - n) * (3.0 * a * a - n) * u3) +
                 wl * (-2.0 * a * id2 + 4.0 * a * (a * a + n) * id3);
    double u_t[3];
    for (int t = 0; t < 3; ++t) {
      u_t[t] = 2.0 * a * v[t] * u2;
      const double s_t = 2.0 * w[t] * v[t];
      const double h_t = 2.0 * a * v[t] * id2;
      grad[t] = s_t * u + s * u_t[t] + wl * h_t;
      const double u_at = 2.0 * v[t] * u2 + 4.0 * a * v[t] * u * u_a;
      const double h_at = 2.0 * v[t] * id2 - 8.0 * a * a * v[t] * id3;
      hess(t, 3) = hess(3, t) = s_t * u_a + s * u_at + wl * h_at;
    }
    for (int t = 0; t < 3; ++t) {
      for (int r = 0; r <= t; ++r) {
        const double delta = t == r ? 1.0 : 0.0;
        const double u_tr = 2.0 * a * delta * u2 + 4.0 * a * v[t] * u * u_t[r];
        const double h_tr = 2.0 * a * delta * id2 + 8.0 * a * v[t] * v[r] * id3;
        hess(t, r) = hess(r, t) = 2.0 * w[t] * delta * u + 2.0 * w[t] * v[t] * u_t[r] +
                                  2.0 * w[r] * v[r] * u_t[t] + s * u_tr + wl * h_tr;
      }
    }
    // To force slots: a is the normal slot, v_t = scale * f_slot.
    double* g = gradient->data() + 4 * i;
    Matrix4& h = (*hessian)[i];
    h.setIdentity();
    g[kNormalSlot] = b.linear + grad[3];
    h(kNormalSlot, kNormalSlot) = hess(3, 3);
    for (int sl : {0, 1, 3}) {
      if (!b.active[sl]) continue;
      const int t = kRowOfSlot[sl];
      g[sl] = b.scale[sl] * grad[t];
      h(sl, kNormalSlot) = h(kNormalSlot, sl) = b.scale[sl] * hess(t, 3);
      for (int sm : {0, 1, 3}) {
        if (!b.active[sm]) continue;
        h(sl, sm) = b.scale[sl] * b.scale[sm] * hess(t, kRowOfSlot[sm]);
      }
    }
    const LimitBarrier limit = Limit(b, a);
    psi += limit.value;
    g[kNormalSlot] += limit.d1;
    h(kNormalSlot, kNormalSlot) += limit.d2;
    if (log_barrier_ > 0.0) {
      const LogTerms l = Logs(b, f);
      const double mu = log_barrier_;
      psi += mu * l.value;
      g[kNormalSlot] += mu * l.d_a;
      h(kNormalSlot, kNormalSlot) += mu * l.d_aa;
      for (int sl : {0, 1, 3}) {
        if (!b.active[sl]) continue;
        const int t = kRowOfSlot[sl];
        g[sl] += mu * b.scale[sl] * l.d_v[t];
        const double hat = mu * b.scale[sl] * l.d_av[t];
        h(sl, kNormalSlot) += hat;
        h(kNormalSlot, sl) += hat;
        for (int sm : {0, 1, 3}) {
          if (!b.active[sm]) continue;
          const int q = kRowOfSlot[sm];
          const double vv = q == t ? l.d_vv_diag : 0.0;
          h(sl, sm) += mu * b.scale[sl] * b.scale[sm] * (vv + l.d_vv_outer * l.v[t] * l.v[q]);
        }
      }
    }
  }
  return psi;
}

double ConeSet::DerivativesByTraces(const Eigen::VectorXd& x, Eigen::VectorXd* gradient,
                                    std::vector<Matrix4>* hessian) const {
  const int k = contact_count();
  gradient->setZero(x.size());
  hessian->resize(k);
  double psi = 0.0;
  for (int i = 0; i < k; ++i) {
    const ConeBlock& b = blocks_[i];
    const double* f = x.data() + 4 * i;
    const Matrix4 inv = InverseP(i, f);
    const Matrix4 y = inv * b.barrier_weight.asDiagonal() * inv;
    psi += b.linear * f[kNormalSlot] + b.barrier_weight.dot(inv.diagonal());

    // E_j for each active slot, then X E_j and Y E_j.
    std::array<Matrix4, 4> xe, ye;
    for (int s = 0; s < 4; ++s) {
      if (!b.active[s]) continue;
      Matrix4 e = Matrix4::Zero();
      if (s == kNormalSlot) {
        for (int r = 0; r < 4; ++r) e(r, r) = b.real_row[r] ? 1.0 : 0.0;
      } else {
        e(kRowOfSlot[s], kLastRow) = e(kLastRow, kRowOfSlot[s]) = b.scale[s];
      }
      xe[s] = inv * e;
      ye[s] = y * e;
    }
    double* g = gradient->data() + 4 * i;
    Matrix4& h = (*hessian)[i];
    h.setIdentity();
    for (int s = 0; s < 4; ++s) {
      if (!b.active[s]) continue;
      g[s] = (s == kNormalSlot ? b.linear : 0.0) - ye[s].trace();
      for (int t = 0; t <= s; ++t) {
        if (!b.active[t]) continue;
        // d^2 tr(W_i P^-1) / df_s df_t = 2 tr(Y E_s X E_t).
        const double v = 2.0 * (ye[s].cwiseProduct(xe[t].transpose())).sum();
        h(s, t) = h(t, s) = v;
      }
    }
    const LimitBarrier limit = Limit(b, f[kNormalSlot]);
    psi += limit.value;
    g[kNormalSlot] += limit.d1;
    h(kNormalSlot, kNormalSlot) += limit.d2;
  }
  return psi;
}

Eigen::VectorXd ConeSet::FrobeniusWeights() const {
  Eigen::VectorXd d = Eigen::VectorXd::Ones(4 * contact_count());
  for (int i = 0; i < contact_count(); ++i) {
    const ConeBlock& b = blocks_[i];
    double diag = 0.0;
    for (int r = 0; r < 4; ++r) diag += b.real_row[r] ? 1.0 : 0.0;
    if (b.max_normal > 0.0) diag += 1.0;  // the limit block's entry
    d[4 * i + kNormalSlot] = diag;
    for (int s : {0, 1, 3}) {
      if (b.active[s]) d[4 * i + s] = 2.0 * b.scale[s] * b.scale[s];
    }
  }
  return d;
}

double ConeSet::MaxAbsEntry(const Eigen::VectorXd& d) const {
  double m = 0.0;
  for (int i = 0; i < contact_count(); ++i) {
    const ConeBlock& b = blocks_[i];
    const double* v = d.data() + 4 * i;
    m = std::max(m, std::abs(v[kNormalSlot]));
    for (int s : {0, 1, 3}) {
      if (b.active[s]) m = std::max(m, std::abs(b.scale[s] * v[s]));
    }
  }
  return m;
}

double ContactMargin(const ContactFrame& frame, const double* force) {
  return MarginFromFactors(frame.alpha, frame.beta, force);
}

Eigen::VectorXd Margins(const GraspModel& model, const Eigen::VectorXd& x) {
  Eigen::VectorXd rho;
  Margins(model, x, &rho);
  return rho;
}

void Margins(const GraspModel& model, const Eigen::VectorXd& x, Eigen::VectorXd* rho) {
  const int k = model.contact_count();
  rho->resize(k);
  for (int i = 0; i < k; ++i) {
    (*rho)[i] = ContactMargin(model.frame(i), x.data() + 4 * i);
  }
}

double MinMargin(const GraspModel& model, const Eigen::VectorXd& x) {
  double m = std::numeric_limits<double>::infinity();
  for (int i = 0; i < model.contact_count(); ++i) {
    const double rho = ContactMargin(model.frame(i), x.data() + 4 * i);
    if (std::isnan(rho)) return rho;  // fails every "above the floor" test
    m = std::min(m, rho);
  }
  return m;
}

ForceMatrix ToForceMatrix(const Eigen::VectorXd& x) {
  const int k = static_cast<int>(x.size() / 4);
  return Eigen::Map<const ForceMatrix>(x.data(), k, 4);
}

}  // namespace internal
}  // namespace grasp
