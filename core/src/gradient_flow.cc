// Eq. (22) read literally, without forming A or its (4k)^2 projector.
//
// The structured matrices are vec(P) = B f, where B's columns vec(E_j) are
// mutually orthogonal with ||E_j||_F^2 = w_j. The Euclidean projection of a
// vector z of vec(P) space onto {B f : G f = 0} is therefore B d with
//   d = W^-1/2 (I - Gt^+ Gt) W^-1/2 B^T z,   Gt = G W^-1/2,
// and B^T vec(P^-1 W_i P^-1 - W_p) is minus the gradient of psi in force
// space. So one step costs a gradient, a rank-6 projection and a scan.
#include <Eigen/QR>
#include <cmath>
#include <limits>

#include "grasp/core/solver.h"
#include "optimizer.h"

namespace grasp::internal {

constexpr int kReprojectEvery = 8;

void RunGradientFlow(const OptimizeContext& c, OptimizeResult* result) {
  ResetResult(result);
  OptimizeResult& r = *result;
  Eigen::VectorXd& x = r.x;
  const GraspModel& model = *c.model;
  const int k = model.contact_count();
  const int n = model.size();

  const Eigen::VectorXd w_inv_sqrt = c.cones->FrobeniusWeights().cwiseSqrt().cwiseInverse();
  const Eigen::MatrixXd gt_t = (model.scaled_matrix() * w_inv_sqrt.asDiagonal()).transpose();
  const Eigen::HouseholderQR<Eigen::MatrixXd> qr(gt_t);
  Eigen::Matrix<double, Eigen::Dynamic, 6> q = Eigen::MatrixXd::Identity(n, 6);
  qr.householderQ().applyThisOnTheLeft(q);

  bool has_limits = false;
  for (int i = 0; i < k; ++i) has_limits |= model.frame(i).max_normal_force > 0.0;
  const auto below_limits = [&](const Eigen::VectorXd& v) {
    for (int i = 0; i < k; ++i) {
      const double fmax = model.frame(i).max_normal_force;
      if (fmax > 0.0 && !(v[4 * i + 2] < fmax)) return false;
    }
    return true;
  };

  std::vector<ContactViolation> v(k);
  for (int i = 0; i < k; ++i) v[i].contact = i;

  const int max_iterations = c.options->ResolvedMaxIterations();
  const double theta = c.options->step.value_or(0.05);  // resolved by the solver
  Eigen::VectorXd g(n), z(n), d(n), next(n);
  for (int it = 1; it <= max_iterations; ++it) {
    // d = -W^-1/2 (I - Q Q^T) W^-1/2 grad psi, contact by contact with
    // fixed-size blocks (two passes: Q^T z needs all of z).
    c.cones->Gradient(x, &g);
    Eigen::Matrix<double, 6, 1> qz = Eigen::Matrix<double, 6, 1>::Zero();
    for (int i = 0; i < k; ++i) {
      const Eigen::Vector4d zi = -w_inv_sqrt.segment<4>(4 * i).cwiseProduct(g.segment<4>(4 * i));
      z.segment<4>(4 * i) = zi;
      qz.noalias() += q.middleRows<4>(4 * i).transpose() * zi;
    }
    for (int i = 0; i < k; ++i) {
      const Eigen::Vector4d zi = z.segment<4>(4 * i) - q.middleRows<4>(4 * i) * qz;
      d.segment<4>(4 * i) = w_inv_sqrt.segment<4>(4 * i).cwiseProduct(zi);
    }
    const double scale = c.cones->MaxAbsEntry(d);
    if (!(scale > 0.0) || !std::isfinite(scale)) {
      r.message = scale > 0.0 ? "flow direction is not finite" : "flow direction vanished";
      break;
    }
    double step = theta / scale;
    next = x + step * d;
    // The literal flow only keeps the normal-force limits; with a margin floor
    // it also stays strictly inside the tightened cones.
    for (int halving = 0; halving < 60; ++halving) {
      const bool ok =
          c.guard_cones ? c.cones->StrictlyInside(next) : (!has_limits || below_limits(next));
      if (ok) break;
      step *= 0.5;
      next = x + step * d;
    }
    // The direction lies in null(G) up to round-off; removing the drift
    // every few steps keeps |G f + f_e| at round-off level throughout.
    if (it % kReprojectEvery == 0 || it == max_iterations) ProjectOntoEquilibrium(c, &next);
    x.swap(next);
    r.iterations = it;

    // The paper's detector: rho_i > 0 and f3 > 0, i.e. f3 > 0 and
    // f3^2 > (f1^2 + f2^2)/mu + f4^2/mu_t.
    for (int i = 0; i < k; ++i) {
      const ContactFrame& f = model.frame(i);
      const double* fi = x.data() + 4 * i;
      const double a2 = f.alpha * f.alpha, b2 = f.beta * f.beta;
      const double q = a2 * (fi[0] * fi[0] + fi[1] * fi[1]) + b2 * fi[3] * fi[3];
      if (fi[2] > 0.0 && fi[2] * fi[2] > q) continue;
      if (v[i].count == 0) v[i].first_iteration = it;
      v[i].last_iteration = it;
      ++v[i].count;
    }
    if (!Emit(c, Phase::kOptimize, it, x, step * scale, it == max_iterations)) {
      r.cancelled = true;
      break;
    }
  }
  for (const ContactViolation& cv : v) {
    if (cv.count > 0) r.violations.push_back(cv);
  }
  r.decrement = NewtonDecrement(c, x);
  r.converged = MeetsCertificate(c, r.decrement, c.cones->Cost(x));
}

}  // namespace grasp::internal
