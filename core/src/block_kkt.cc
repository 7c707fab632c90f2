#include "block_kkt.h"

#include <Eigen/Cholesky>
#include <Eigen/LU>  // the 4x4 inverse
#include <cmath>
#include <memory>
#include <vector>

#include "friction_cone.h"  // kNormalSlot
#include "newton_kkt.h"
#include "small_lu.h"

namespace grasp::internal {
namespace {

// The eliminated KKT system for M globals and R equality rows, factorised
// once and solved for any right-hand side (b1, b2, b3) of
//   H dh + C dg + A_h^T nu = b1,  C^T dh + E dg + A_g^T nu = b2,
//   A_h dh + A_g dg = b3.
// Sizes are compile-time so that every small product is inlined.
template <int M, int R>
class Eliminated {
 public:
  static constexpr int C = M + R;
  using Columns = Eigen::Matrix<double, 4, C>;
  using Reduced = Eigen::Matrix<double, C, C>;
  using Globals = Eigen::Matrix<double, M, 1>;
  using Rows = Eigen::Matrix<double, R, 1>;
  using Both = Eigen::Matrix<double, C, 1>;

  // z_i = H_i^-1 b_i and block i's share of s_, for b_i whose columns
  // before First are zero (their z and s entries are exactly zero) and, with
  // a unit slot >= 0, whose last column is that slot's unit vector (the
  // phase-I's normalisation row, sum f3 + s = 1): its z column is a column of
  // H_i^-1 and its entries of s are z's entries in that slot, b_j . H^-1 e_q
  // = (H^-1 b_j)_q, with no products.
  template <int First>
  void AddBlock(int i, int unit, const Eigen::Vector2d* hint) {
    const Columns& b = columns_[i];
    Columns& z = z_[i];
    constexpr int kMiddle = C - First - 1;
    if constexpr (First > 0) z.template leftCols<First>().setZero();
    // The last global's column (M - 1) from the hint: a column of H^-1.
    const bool hinted = hint != nullptr && M > 0 && First <= M - 1;
    if (hinted) {
      constexpr int kRest = C - M - 1;  // between it and the unit column
      z.col(M - 1) = (*hint)[1] * inverse_[i].col(kNormalSlot);
      z(kNormalSlot, M - 1) += (*hint)[0];
      z.template middleCols<kRest>(M).noalias() = inverse_[i] * b.template middleCols<kRest>(M);
      if constexpr (First < M - 1) {
        z.template middleCols<M - 1 - First>(First).noalias() =
            inverse_[i] * b.template middleCols<M - 1 - First>(First);
      }
    } else {
      z.template middleCols<kMiddle>(First).noalias() =
          inverse_[i] * b.template middleCols<kMiddle>(First);
    }
    const int last = unit >= 0 ? C - 1 : C;
    if (unit >= 0) {
      z.col(C - 1) = inverse_[i].col(unit);
    } else {
      z.col(C - 1).noalias() = inverse_[i] * b.col(C - 1);
    }
    // The upper triangle only (s is symmetric), coefficient-wise: at
    // 9 x 4 x 9 (phase-I) Eigen's operator* would take its general matrix
    // product, packing and all, for every block. The hinted column's row is
    // b_l . H^-1 c = rho b(n, l) + eps z(n, l), and the unit column's
    // entries z's entries in that slot: no dot products for either.
    const int hinted_row = hinted ? M - 1 : -1;
#pragma GCC unroll 16
    for (int l = First; l < last; ++l) {
      for (int j = First; j <= l; ++j) {
        s_(j, l) += j == hinted_row
                        ? (*hint)[0] * b(kNormalSlot, l) + (*hint)[1] * z(kNormalSlot, l)
                        : b.col(j).dot(z.col(l));
      }
    }
    if (unit >= 0) {
      for (int j = First; j < C; ++j) s_(j, C - 1) += z(unit, j);
    }
  }

  static const Eigen::Vector2d* Hint(const BlockKktProblem& p, int i) {
    return p.last_coupling != nullptr ? &(*p.last_coupling)[i] : nullptr;
  }

  // The slot q where b's last column is the unit vector e_q, or -1.
  static int UnitSlot(const Columns& b) {
    int q = -1;
    for (int r = 0; r < 4; ++r) {
      const double v = b(r, C - 1);
      if (v == 0.0) continue;
      if (v != 1.0 || q >= 0) return -1;
      q = r;
    }
    return q;
  }

  // s_ = [C, A_h^T]^T H^-1 [C, A_h^T], with H^-1 and H^-1 [C, A_h^T] per
  // block for the solves.
  bool EliminateBlocks(const BlockKktProblem& p) {
    k_ = static_cast<int>(p.blocks->size());
    inverse_.resize(k_);
    columns_.resize(k_);
    z_.resize(k_);
    y_.resize(k_);
    s_.setZero();
    for (int i = 0; i < k_; ++i) {
      // The blocks are Hessians of strictly convex barriers at interior
      // points, positive definite by construction: the closed-form 4x4
      // inverse is the cheapest way to apply them (refinement below absorbs
      // its rounding). Badly conditioned blocks, where cofactors lose the
      // sign, go through Cholesky.
      const Eigen::Matrix4d& h = (*p.blocks)[i];
      inverse_[i] = h.inverse();
      if (!inverse_[i].allFinite() || !(inverse_[i].diagonal().array() > 0.0).all()) {
        const Eigen::LLT<Eigen::Matrix4d> llt(h);
        if (llt.info() != Eigen::Success) return false;
        inverse_[i] = llt.solve(Eigen::Matrix4d::Identity());
      }
      columns_[i] = BlockColumns(p, i);
      // The first global's coupling is zero at most contacts (the phase-I's
      // s couples only through normal-force limits): its products are
      // skipped, which changes no sum.
      if constexpr (M > 0) {
        if (columns_[i].col(0).isZero(0.0)) {
          AddBlock<1>(i, UnitSlot(columns_[i]), Hint(p, i));
          continue;
        }
      }
      AddBlock<0>(i, UnitSlot(columns_[i]), Hint(p, i));
    }
    s_.template triangularView<Eigen::StrictlyLower>() = s_.transpose();
    return true;
  }

  // same_blocks: H, C and A as in the last Factor (only E changed), whose
  // elimination (the O(k) part) is kept.
  bool Factor(const BlockKktProblem& p, bool same_blocks) {
    if (!same_blocks || !eliminated_) {
      eliminated_ = false;
      if (!EliminateBlocks(p)) return false;
      eliminated_ = true;
    }
    const Reduced& s = s_;
    Reduced kkt = Reduced::Zero();
    if constexpr (M > 0) {
      Eigen::Matrix<double, M, R> ag_t = Eigen::Matrix<double, M, R>::Zero();
      if (p.global_rows) ag_t = p.global_rows->transpose();
      kkt.template topLeftCorner<M, M>() = *p.global_hessian - s.template topLeftCorner<M, M>();
      kkt.template topRightCorner<M, R>() = ag_t - s.template topRightCorner<M, R>();
      kkt.template bottomLeftCorner<R, M>() = kkt.template topRightCorner<M, R>().transpose();
    }
    kkt.template bottomRightCorner<R, R>() = -s.template bottomRightCorner<R, R>();
    lu_.Compute(kkt);
    // Partial pivoting has no rank test: reject a (near) singular pivot.
    const double smallest = lu_.matrixLU().diagonal().cwiseAbs().minCoeff();
    const double largest = lu_.matrixLU().diagonal().cwiseAbs().maxCoeff();
    return std::isfinite(largest) && smallest > 1e-14 * largest;
  }

  void Solve(const Eigen::VectorXd& b1, const Globals& b2, const Rows& b3, Eigen::VectorXd* dh,
             Globals* dg, Rows* nu) {
    Both rhs;
    if constexpr (M > 0) rhs.template head<M>() = b2;
    rhs.template tail<R>() = b3;
    for (int i = 0; i < k_; ++i) {
      y_[i].noalias() = inverse_[i] * b1.segment<4>(4 * i);
      rhs.noalias() -= columns_[i].transpose() * y_[i];
    }
    const Both sol = lu_.Solve(rhs);
    dh->resize(4 * k_);
    for (int i = 0; i < k_; ++i) dh->segment<4>(4 * i) = y_[i] - z_[i] * sol;
    if constexpr (M > 0) *dg = sol.template head<M>();
    *nu = sol.template tail<R>();
  }

  // step^T H step, block by block (positive, unlike -g . step, which
  // cancels near the optimum).
  double Curvature(const BlockKktProblem& p, const Eigen::VectorXd& dh, const Globals& dg) const {
    double dec = 0.0;
    for (int i = 0; i < k_; ++i) {
      const Eigen::Vector4d d = dh.segment<4>(4 * i);
      dec += d.dot((*p.blocks)[i] * d);
    }
    if constexpr (M > 0) {
      for (int i = 0; i < k_; ++i) {
        const Eigen::Matrix<double, 4, M> ci = p.coupling->template middleRows<4>(4 * i);
        dec += 2.0 * dh.template segment<4>(4 * i).dot(ci * dg);
      }
      const Eigen::Matrix<double, M, M> e = *p.global_hessian;  // fixed size: no allocation
      dec += dg.dot(e * dg);
    }
    return dec;
  }

  // The exact step of a system with b3 = 0 keeps the equality rows and has
  // d^T H d = b . d (curvature: Curvature(p, dh, dg)); a step that does both
  // to 1e-7 needs no refinement.
  bool Consistent(const BlockKktProblem& p, double curvature, const Eigen::VectorXd& b1,
                  const Globals& b2, const Eigen::VectorXd& dh, const Globals& dg) const {
    double slope = b1.dot(dh);
    if constexpr (M > 0) slope += b2.dot(dg);
    if (!(std::abs(slope - curvature) <= 1e-7 * std::abs(curvature))) return false;
    Rows rows = Rows::Zero();
    double scale = 0.0;
    for (int i = 0; i < k_; ++i) {
      const Eigen::Matrix<double, R, 4> a = p.rows->template middleCols<4>(4 * i);
      const Eigen::Vector4d d = dh.segment<4>(4 * i);
      rows.noalias() += a * d;
      scale += (a.cwiseAbs() * d.cwiseAbs()).sum();
    }
    if constexpr (M > 0) {
      if (p.global_rows) {
        const Eigen::Matrix<double, R, M> ag = *p.global_rows;  // fixed size: no allocation
        rows.noalias() += ag * dg;
        scale += (ag.cwiseAbs() * dg.cwiseAbs()).sum();
      }
    }
    return rows.cwiseAbs().maxCoeff() <= 1e-12 * scale + 1e-300;
  }

  // Residuals of the full system at (dh, dg, nu).
  void Residual(const BlockKktProblem& p, const Eigen::VectorXd& b1, const Globals& b2,
                const Rows& b3, const Eigen::VectorXd& dh, const Globals& dg, const Rows& nu,
                Eigen::VectorXd* r1, Globals* r2, Rows* r3) const {
    *r1 = b1;
    *r2 = b2;
    *r3 = b3;
    for (int i = 0; i < k_; ++i) {
      const Eigen::Vector4d d = dh.segment<4>(4 * i);
      const Eigen::Matrix<double, R, 4> a = p.rows->template middleCols<4>(4 * i);
      r1->segment<4>(4 * i) -= (*p.blocks)[i] * d + a.transpose() * nu;
      r3->noalias() -= a * d;
    }
    if constexpr (M > 0) {
      // Contact by contact with fixed-size blocks: a dynamic (4k x M)
      // product would go through a general matrix product for any k.
      for (int i = 0; i < k_; ++i) {
        const Eigen::Matrix<double, 4, M> ci = p.coupling->template middleRows<4>(4 * i);
        r1->template segment<4>(4 * i).noalias() -= ci * dg;
        r2->noalias() -= ci.transpose() * dh.template segment<4>(4 * i);
      }
      const Eigen::Matrix<double, M, M> e = *p.global_hessian;
      r2->noalias() -= e * dg;
      if (p.global_rows) {
        r2->noalias() -= p.global_rows->transpose() * nu;
        r3->noalias() -= *p.global_rows * dg;
      }
    }
  }

  bool Run(const BlockKktProblem& p, BlockKktStep* step, bool same_blocks) {
    if (!Factor(p, same_blocks)) return false;
    b1_ = -*p.gradient;
    Globals b2 = Globals::Zero();
    if constexpr (M > 0) b2 = -*p.global_gradient;
    const Rows b3 = Rows::Zero();
    Globals dg = Globals::Zero();
    Rows nu;
    Solve(b1_, b2, b3, &dh_, &dg, &nu);
    // Iterative refinement: the eliminated system is ill-conditioned when the
    // blocks' curvatures differ by many orders (forces near a cone's edge
    // next to large ones); refinement recovers the digits elimination loses.
    // Skipped for a step that is already consistent: on the equality rows
    // and with d^T H d = -g . d, as the exact step is. A second round only
    // when the first still changed the step.
    double curvature = Curvature(p, dh_, dg);
    const bool consistent = Consistent(p, curvature, b1_, b2, dh_, dg);
    for (int round = 0; round < (consistent ? 0 : 2); ++round) {
      Globals r2, ddg = Globals::Zero();
      Rows r3, dnu;
      Residual(p, b1_, b2, b3, dh_, dg, nu, &r1_, &r2, &r3);
      Solve(r1_, r2, r3, &ddh_, &ddg, &dnu);
      dh_ += ddh_;
      dg += ddg;
      nu += dnu;
      if (ddh_.squaredNorm() <= 1e-16 * dh_.squaredNorm()) break;
    }
    if (!consistent) curvature = Curvature(p, dh_, dg);  // of the refined step
    step->dh = dh_;
    step->dg = dg;
    step->nu = nu;
    step->decrement_squared = curvature;
    return step->dh.allFinite() && step->dg.allFinite();
  }

 private:
  static Columns BlockColumns(const BlockKktProblem& p, int i) {
    Columns b;
    if constexpr (M > 0) b.template leftCols<M>() = p.coupling->template middleRows<4>(4 * i);
    b.template rightCols<R>() = p.rows->template middleCols<4>(4 * i).transpose();
    return b;
  }

  int k_ = 0;
  std::vector<Eigen::Matrix4d> inverse_;
  // [C, A_h^T] per block, and H^-1 times it.
  std::vector<Columns, Eigen::aligned_allocator<Columns>> columns_, z_;
  std::vector<Eigen::Vector4d> y_;
  Reduced s_;
  bool eliminated_ = false;  // s_ and the blocks' inverses hold a problem's elimination
  SmallLu<C> lu_;
  Eigen::VectorXd b1_, dh_, r1_, ddh_;
};

}  // namespace

// The two shapes the core needs: Newton (no globals, G's 6 rows) and the
// phase-I problem (s and u; G's rows and the normalisation).
class BlockKktSolver::Workspace {
 public:
  NewtonKkt newton;
  Eliminated<2, 7> phase_one;
};

BlockKktSolver::BlockKktSolver() : workspace_(new Workspace) {}
BlockKktSolver::~BlockKktSolver() { delete workspace_; }

bool BlockKktSolver::Solve(const BlockKktProblem& p, BlockKktStep* step, bool same_blocks) {
  const int m = p.coupling ? static_cast<int>(p.coupling->cols()) : 0;
  const int r = static_cast<int>(p.rows->rows());
  if (m == 0 && r == 6) return workspace_->newton.Run(p, step);
  if (m == 2 && r == 7) return workspace_->phase_one.Run(p, step, same_blocks);
  return false;
}

}  // namespace grasp::internal
