#include "block_kkt.h"

#include <Eigen/Cholesky>
#include <Eigen/LU>

namespace grasp::internal {
namespace {
constexpr int kMaxColumns = 16;  // 1 + globals + rows
using BlockColumns = Eigen::Matrix<double, 4, Eigen::Dynamic, 0, 4, kMaxColumns>;
using Small = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, 0,
                            kMaxColumns, kMaxColumns>;
}  // namespace

bool SolveBlockKkt(const BlockKktProblem& p, BlockKktStep* step) {
  const std::vector<Eigen::Matrix4d>& blocks = *p.blocks;
  const int k = static_cast<int>(blocks.size());
  const int m = p.coupling ? static_cast<int>(p.coupling->cols()) : 0;
  const int r = static_cast<int>(p.rows->rows());
  const int c = 1 + m + r;
  if (c > kMaxColumns) return false;

  // S = sum_i B_i^T H_i^-1 B_i with B_i = [g_i, C_i, A_i^T].
  Small s = Small::Zero(c, c);
  std::vector<BlockColumns> z(k);
  for (int i = 0; i < k; ++i) {
    BlockColumns b(4, c);
    b.col(0) = p.gradient->segment<4>(4 * i);
    if (m > 0) b.middleCols(1, m) = p.coupling->middleRows(4 * i, 4);
    b.rightCols(r) = p.rows->middleCols(4 * i, 4).transpose();
    Eigen::LLT<Eigen::Matrix4d> llt(blocks[i]);
    if (llt.info() != Eigen::Success) return false;
    z[i] = llt.solve(b);
    s.noalias() += b.transpose() * z[i];
  }

  // Reduced system in [dg; nu].
  const int n = m + r;
  Small kkt = Small::Zero(n, n);
  Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxColumns, 1> rhs(n);
  if (m > 0) {
    kkt.topLeftCorner(m, m) = *p.global_hessian - s.block(1, 1, m, m);
    Small ag_t = Small::Zero(m, r);
    if (p.global_rows) ag_t = p.global_rows->transpose();
    kkt.topRightCorner(m, r) = ag_t - s.block(1, 1 + m, m, r);
    kkt.bottomLeftCorner(r, m) = kkt.topRightCorner(m, r).transpose();
    rhs.head(m) = -*p.global_gradient + s.block(1, 0, m, 1);
  }
  kkt.bottomRightCorner(r, r) = -s.block(1 + m, 1 + m, r, r);
  rhs.tail(r) = s.block(1 + m, 0, r, 1);

  Eigen::FullPivLU<Small> lu(kkt);
  if (!lu.isInvertible()) return false;
  const Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxColumns, 1> sol =
      lu.solve(rhs);

  Eigen::Matrix<double, Eigen::Dynamic, 1, 0, kMaxColumns, 1> coeff(c);
  coeff[0] = 1.0;
  coeff.tail(n) = sol;
  step->dh.resize(4 * k);
  for (int i = 0; i < k; ++i) step->dh.segment<4>(4 * i) = -(z[i] * coeff);
  step->dg = sol.head(m);
  double dec = -p.gradient->dot(step->dh);
  if (m > 0) dec -= p.global_gradient->dot(step->dg);
  step->decrement_squared = dec;
  return step->dh.allFinite() && step->dg.allFinite();
}

}  // namespace grasp::internal
