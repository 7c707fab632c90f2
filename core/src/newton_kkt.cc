#include "newton_kkt.h"

#include <Eigen/Cholesky>
#include <Eigen/LU>
#include <cmath>

namespace grasp::internal {
namespace {

// Relative agreement of -g . dh and dh^T H dh that needs no refinement
// (the paper's grasp ends with steps consistent to 1e-9..4e-8).
constexpr double kConsistent = 1e-7;

}  // namespace

bool NewtonKkt::Factor() {
  inverse_.resize(k_);
  at_.resize(k_);
  z_.resize(k_);
  y_.resize(k_);
  Matrix6 s = Matrix6::Zero();  // A H^-1 A^T (its lower triangle is used)
  for (int i = 0; i < k_; ++i) {
    // The blocks are Hessians of strictly convex barriers at interior
    // points, positive definite by construction: the closed-form 4x4
    // inverse is the cheapest way to apply them (refinement absorbs its
    // rounding). Badly conditioned blocks, where cofactors lose the sign,
    // go through Cholesky.
    const Eigen::Matrix4d& h = (*blocks_)[i];
    inverse_[i] = h.inverse();
    if (!inverse_[i].allFinite() || !(inverse_[i].diagonal().array() > 0.0).all()) {
      const Eigen::LLT<Eigen::Matrix4d> llt(h);
      if (llt.info() != Eigen::Success) return false;
      inverse_[i] = llt.solve(Eigen::Matrix4d::Identity());
    }
    at_[i] = A(i).transpose();
    z_[i].noalias() = inverse_[i] * at_[i];
    s.noalias() += A(i) * z_[i];
  }
  // S = L D L^T (no square roots on the pivots' dependency chain); a pivot
  // that is not positive, or tiny against the largest, is a (near) singular
  // system.
  return s_ldlt_.Compute(s);
}

void NewtonKkt::Solve(const Eigen::VectorXd& b1, const Vector6& b3, Eigen::VectorXd* dh,
                      Vector6* nu) {
  // Eliminating dh: -S nu = b3 - A H^-1 b1.
  Vector6 rhs = b3;
  for (int i = 0; i < k_; ++i) {
    y_[i].noalias() = inverse_[i] * b1.segment<4>(4 * i);
    rhs.noalias() -= A(i) * y_[i];
  }
  *nu = s_ldlt_.Solve(-rhs);
  dh->resize(4 * k_);
  for (int i = 0; i < k_; ++i) {
    dh->segment<4>(4 * i) = y_[i];
    dh->segment<4>(4 * i).noalias() -= z_[i] * *nu;
  }
}

void NewtonKkt::Residual(const Eigen::VectorXd& b1, const Vector6& b3, const Eigen::VectorXd& dh,
                         const Vector6& nu, Eigen::VectorXd* r1, Vector6* r3) const {
  r1->resize(4 * k_);
  *r3 = b3;
  for (int i = 0; i < k_; ++i) {
    const Eigen::Vector4d d = dh.segment<4>(4 * i);
    Eigen::Vector4d r = b1.segment<4>(4 * i);
    r.noalias() -= (*blocks_)[i] * d;
    r.noalias() -= at_[i] * nu;
    r1->segment<4>(4 * i) = r;
    r3->noalias() -= A(i) * d;
  }
}

double NewtonKkt::Curvature(const Eigen::VectorXd& dh) const {
  // dh^T H dh, block by block (positive, unlike -g . dh, which cancels near
  // the optimum): the Newton decrement squared.
  double dec = 0.0;
  for (int i = 0; i < k_; ++i) {
    const Eigen::Vector4d d = dh.segment<4>(4 * i);
    dec += d.dot((*blocks_)[i] * d);
  }
  return dec;
}

bool NewtonKkt::Run(const BlockKktProblem& p, BlockKktStep* step) {
  blocks_ = p.blocks;
  rows_ = p.rows;
  k_ = static_cast<int>(p.blocks->size());
  if (!Factor()) return false;
  b1_ = -*p.gradient;
  const Vector6 b3 = Vector6::Zero();
  Vector6 nu;
  Solve(b1_, b3, &dh_, &nu);
  // Iterative refinement: the eliminated system is ill-conditioned when the
  // blocks' curvatures differ by many orders (forces near a cone's edge
  // next to large ones); refinement recovers the digits elimination loses.
  // The exact step has -g . dh = dh^T H dh: a step that meets it to 1e-7
  // is kept as it is (Newton's answers then agree with always refining to
  // ~1e-13 of the force; NewtonStep accepts steps to 1e-6); otherwise up to
  // two rounds, the second only when the first still changed the step.
  double dec = Curvature(dh_);
  if (!(std::abs(b1_.dot(dh_) - dec) <= kConsistent * dec)) {
    for (int round = 0; round < 2; ++round) {
      Vector6 r3, dnu;
      Residual(b1_, b3, dh_, nu, &r1_, &r3);
      Solve(r1_, r3, &ddh_, &dnu);
      dh_ += ddh_;
      nu += dnu;
      if (ddh_.squaredNorm() <= 1e-16 * dh_.squaredNorm()) break;
    }
    dec = Curvature(dh_);
  }
  step->dh = dh_;
  step->dg.resize(0);
  step->nu.resize(0);  // (only the phase-I shape reports its multipliers)
  step->decrement_squared = dec;
  return step->dh.allFinite();
}

}  // namespace grasp::internal
