#include "block_kkt.h"

#include <Eigen/Cholesky>
#include <Eigen/LU>

#include <vector>

namespace grasp::internal {
namespace {

constexpr int kMaxColumns = 16;  // globals + rows
using BlockColumns = Eigen::Matrix<double, 4, Eigen::Dynamic, 0, 4, kMaxColumns>;
using Small = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0,
                            kMaxColumns, kMaxColumns>;
using SmallVector = Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxColumns, 1>;

// The eliminated KKT system, factorised once and solved for any right-hand
// side (b1, b2, b3) of
//   H dh + C dg + A_h^T nu = b1,  C^T dh + E dg + A_g^T nu = b2,
//   A_h dh + A_g dg = b3.
class Factorization {
 public:
  bool Factor(const BlockKktProblem& p) {
    p_ = &p;
    k_ = static_cast<int>(p.blocks->size());
    m_ = p.coupling ? static_cast<int>(p.coupling->cols()) : 0;
    r_ = static_cast<int>(p.rows->rows());
    const int c = m_ + r_;
    if (c > kMaxColumns) return false;
    llt_.resize(k_);
    z_.resize(k_);
    Small s = Small::Zero(c, c);  // [C, A_h^T]^T H^-1 [C, A_h^T]
    for (int i = 0; i < k_; ++i) {
      llt_[i].compute((*p.blocks)[i]);
      if (llt_[i].info() != Eigen::Success) return false;
      const BlockColumns b = Columns(i);
      z_[i] = llt_[i].solve(b);
      s.noalias() += b.transpose() * z_[i];
    }
    Small kkt = Small::Zero(c, c);
    if (m_ > 0) {
      kkt.topLeftCorner(m_, m_) = *p.global_hessian - s.topLeftCorner(m_, m_);
      Small ag_t = Small::Zero(m_, r_);
      if (p.global_rows) ag_t = p.global_rows->transpose();
      kkt.topRightCorner(m_, r_) = ag_t - s.topRightCorner(m_, r_);
      kkt.bottomLeftCorner(r_, m_) = kkt.topRightCorner(m_, r_).transpose();
    }
    kkt.bottomRightCorner(r_, r_) = -s.bottomRightCorner(r_, r_);
    lu_.compute(kkt);
    return lu_.isInvertible();
  }

  void Solve(const Eigen::VectorXd& b1, const SmallVector& b2,
             const SmallVector& b3, Eigen::VectorXd* dh, SmallVector* dg,
             SmallVector* nu) const {
    // y_i = H_i^-1 b1_i; reduced right-hand side.
    SmallVector rhs(m_ + r_);
    rhs.head(m_) = b2;
    rhs.tail(r_) = b3;
    std::vector<Eigen::Vector4d> y(k_);
    for (int i = 0; i < k_; ++i) {
      y[i] = llt_[i].solve(b1.segment<4>(4 * i));
      rhs.noalias() -= Columns(i).transpose() * y[i];
    }
    const SmallVector sol = lu_.solve(rhs);
    dh->resize(4 * k_);
    for (int i = 0; i < k_; ++i) dh->segment<4>(4 * i) = y[i] - z_[i] * sol;
    *dg = sol.head(m_);
    *nu = sol.tail(r_);
  }

  // Residuals of the full system at (dh, dg, nu).
  void Residual(const Eigen::VectorXd& b1, const SmallVector& b2,
                const SmallVector& b3, const Eigen::VectorXd& dh,
                const SmallVector& dg, const SmallVector& nu,
                Eigen::VectorXd* r1, SmallVector* r2, SmallVector* r3) const {
    const BlockKktProblem& p = *p_;
    *r1 = b1;
    *r2 = b2;
    *r3 = b3;
    for (int i = 0; i < k_; ++i) {
      const Eigen::Vector4d d = dh.segment<4>(4 * i);
      r1->segment<4>(4 * i) -= (*p.blocks)[i] * d;
      r1->segment<4>(4 * i) -= p.rows->middleCols(4 * i, 4).transpose() * nu;
      r3->noalias() -= p.rows->middleCols(4 * i, 4) * d;
    }
    if (m_ > 0) {
      r1->noalias() -= *p.coupling * dg;
      r2->noalias() -= p.coupling->transpose() * dh + *p.global_hessian * dg;
      if (p.global_rows) {
        r2->noalias() -= p.global_rows->transpose() * nu;
        r3->noalias() -= *p.global_rows * dg;
      }
    }
  }

 private:
  BlockColumns Columns(int i) const {
    BlockColumns b(4, m_ + r_);
    if (m_ > 0) b.leftCols(m_) = p_->coupling->middleRows(4 * i, 4);
    b.rightCols(r_) = p_->rows->middleCols(4 * i, 4).transpose();
    return b;
  }

  const BlockKktProblem* p_ = nullptr;
  int k_ = 0, m_ = 0, r_ = 0;
  std::vector<Eigen::LLT<Eigen::Matrix4d>> llt_;
  std::vector<BlockColumns> z_;
  Eigen::FullPivLU<Small> lu_;
};

}  // namespace

bool SolveBlockKkt(const BlockKktProblem& p, BlockKktStep* step) {
  Factorization f;
  if (!f.Factor(p)) return false;
  const int m = p.coupling ? static_cast<int>(p.coupling->cols()) : 0;
  const int r = static_cast<int>(p.rows->rows());
  const Eigen::VectorXd b1 = -*p.gradient;
  SmallVector b2 = SmallVector::Zero(m);
  if (m > 0) b2 = -*p.global_gradient;
  const SmallVector b3 = SmallVector::Zero(r);

  Eigen::VectorXd dh;
  SmallVector dg, nu;
  f.Solve(b1, b2, b3, &dh, &dg, &nu);
  // Iterative refinement: the eliminated system is ill-conditioned when the
  // blocks' curvatures differ by many orders (forces near a cone's edge next
  // to large ones); two rounds recover the digits the elimination loses.
  for (int round = 0; round < 2; ++round) {
    Eigen::VectorXd r1, ddh;
    SmallVector r2, r3, ddg, dnu;
    f.Residual(b1, b2, b3, dh, dg, nu, &r1, &r2, &r3);
    f.Solve(r1, r2, r3, &ddh, &ddg, &dnu);
    dh += ddh;
    dg += ddg;
    nu += dnu;
  }
  step->dh = dh;
  step->dg = dg;
  // step^T H step, summed block by block (positive, unlike -g . step which
  // cancels near the optimum).
  const int k = static_cast<int>(p.blocks->size());
  double dec = 0.0;
  for (int i = 0; i < k; ++i) {
    const Eigen::Vector4d d = dh.segment<4>(4 * i);
    dec += d.dot((*p.blocks)[i] * d);
  }
  if (m > 0) {
    const Eigen::VectorXd dgx = dg;
    dec += 2.0 * dh.dot(*p.coupling * dgx) + dgx.dot(*p.global_hessian * dgx);
  }
  step->decrement_squared = dec;
  return step->dh.allFinite() && step->dg.allFinite();
}

}  // namespace grasp::internal
