#include "dense_flow.h"

#include <Eigen/LU>
#include <Eigen/QR>
#include <vector>

namespace grasp::testing {
namespace {

// Rows of P_i in eq. (2) order for each force slot of a contact model:
// offset of the block, block size, the row holding each tangential slot.
struct Layout {
  std::vector<int> offset, size;
};

Layout MakeLayout(const GraspModel& m) {
  Layout l;
  int o = 0;
  for (const ContactFrame& f : m.frames()) {
    const int s = ComponentCount(f.model);
    l.offset.push_back(o);
    l.size.push_back(s);
    o += s;
  }
  return l;
}

}  // namespace

DenseGradientFlow::DenseGradientFlow(const GraspModel& model, double force_weight,
                                     double barrier_weight, Projector projector)
    : model_(model), wp_(force_weight), wi_(barrier_weight) {
  const Layout l = MakeLayout(model);
  const int k = model.contact_count();
  n_ = l.offset.back() + l.size.back();
  const int nn = n_ * n_;
  const auto idx = [&](int r, int c) { return c * n_ + r; };  // column-major vec

  // vec(E_j) per force slot.
  basis_.setZero(nn, 4 * k);
  for (int i = 0; i < k; ++i) {
    const ContactFrame& f = model.frame(i);
    const int o = l.offset[i], s = l.size[i], last = o + s - 1;
    for (int r = 0; r < s; ++r) basis_(idx(o + r, o + r), 4 * i + 2) = 1.0;
    if (f.active[0]) {
      basis_(idx(o, last), 4 * i) = basis_(idx(last, o), 4 * i) = f.alpha;
      basis_(idx(o + 1, last), 4 * i + 1) = basis_(idx(last, o + 1), 4 * i + 1) = f.alpha;
    }
    if (f.active[3]) {
      basis_(idx(o + 2, last), 4 * i + 3) = basis_(idx(last, o + 2), 4 * i + 3) = f.beta;
    }
  }

  if (projector == Projector::kFromConstraints) {
    // A1: every entry that the structure pins (zero, equal diagonal,
    // symmetric pair). A2: G applied to the forces read off P.
    std::vector<Eigen::VectorXd> rows;
    std::vector<int> owner(n_, -1);
    for (int i = 0; i < k; ++i)
      for (int r = 0; r < l.size[i]; ++r) owner[l.offset[i] + r] = i;
    for (int c = 0; c < n_; ++c) {
      for (int r = 0; r < n_; ++r) {
        const int i = owner[r];
        const bool same_block = owner[r] == owner[c];
        const int last = same_block ? l.offset[i] + l.size[i] - 1 : -1;
        Eigen::VectorXd row = Eigen::VectorXd::Zero(nn);
        if (!same_block) {
          row[idx(r, c)] = 1.0;  // outside every block: zero
        } else if (r == c) {
          if (r == l.offset[i]) continue;  // first diagonal: the free f3
          row[idx(r, c)] = 1.0;            // equal to the block's first
          row[idx(l.offset[i], l.offset[i])] = -1.0;
        } else if (c == last || r == last) {
          const int t = (c == last) ? r : c;  // tangential row
          const int slot = t - l.offset[i];
          const bool free_entry =
              model.frame(i).model == ContactModel::kSoftFinger
                  ? slot <= 2
                  : (model.frame(i).model == ContactModel::kHardFinger && slot <= 1);
          if (free_entry && r == last) {
            row[idx(r, c)] = 1.0;  // symmetric with (c, r)
            row[idx(c, r)] = -1.0;
          } else if (!free_entry) {
            row[idx(r, c)] = 1.0;
          } else {
            continue;
          }
        } else {
          row[idx(r, c)] = 1.0;  // off-structure entry inside a block
        }
        rows.push_back(row);
      }
    }
    // Forces read off P by the least-squares left inverse of the basis.
    const Eigen::VectorXd d = basis_.colwise().squaredNorm();
    Eigen::MatrixXd read = basis_.transpose();
    for (int j = 0; j < 4 * k; ++j) {
      if (d[j] > 0) read.row(j) /= d[j];
    }
    const Eigen::MatrixXd a2 = model.matrix() * read;
    Eigen::MatrixXd a(rows.size() + 6, nn);
    for (size_t r = 0; r < rows.size(); ++r) a.row(r) = rows[r].transpose();
    a.bottomRows(6) = a2;
    const Eigen::MatrixXd pinv = a.completeOrthogonalDecomposition().pseudoInverse();
    projector_ = Eigen::MatrixXd::Identity(nn, nn) - pinv * a;
  } else if (projector == Projector::kFromBasis) {
    // Basis of {B f : G f = 0}: B times a basis of null(G) (active slots).
    std::vector<int> active;
    for (int i = 0; i < k; ++i)
      for (int j = 0; j < 4; ++j)
        if (model.frame(i).active[j]) active.push_back(4 * i + j);
    Eigen::MatrixXd g(6, active.size()), b(nn, active.size());
    for (size_t j = 0; j < active.size(); ++j) {
      g.col(j) = model.matrix().col(active[j]);
      b.col(j) = basis_.col(active[j]);
    }
    Eigen::FullPivLU<Eigen::MatrixXd> lu(g);
    const Eigen::MatrixXd null_basis = lu.kernel();
    const Eigen::MatrixXd z = (b * null_basis).householderQr().householderQ() *
                              Eigen::MatrixXd::Identity(nn, null_basis.cols());
    projector_ = z * z.transpose();
  }
}

Eigen::MatrixXd DenseGradientFlow::PFromForces(const Eigen::VectorXd& f) const {
  const Eigen::VectorXd v = basis_ * f;
  return Eigen::Map<const Eigen::MatrixXd>(v.data(), n_, n_);
}

Eigen::VectorXd DenseGradientFlow::ForcesFromP(const Eigen::MatrixXd& p) const {
  const Eigen::Map<const Eigen::VectorXd> v(p.data(), n_ * n_);
  const Eigen::VectorXd d = basis_.colwise().squaredNorm();
  Eigen::VectorXd f = basis_.transpose() * v;
  for (int j = 0; j < f.size(); ++j) f[j] = d[j] > 0 ? f[j] / d[j] : 0.0;
  return f;
}

void DenseGradientFlow::Step(Eigen::MatrixXd* p, double theta) const {
  const Eigen::MatrixXd x = p->inverse();
  const Eigen::MatrixXd m = wi_ * x * x - wp_ * Eigen::MatrixXd::Identity(n_, n_);
  const Eigen::Map<const Eigen::VectorXd> v(m.data(), n_ * n_);
  const Eigen::VectorXd y = projector_ * v;
  const double scale = y.cwiseAbs().maxCoeff();
  Eigen::Map<Eigen::VectorXd>(p->data(), n_ * n_) += theta * y / scale;
}

Eigen::VectorXd DenseGradientFlow::ForceGradient(const Eigen::VectorXd& f) const {
  const Eigen::MatrixXd x = PFromForces(f).inverse();
  const Eigen::MatrixXd m = wp_ * Eigen::MatrixXd::Identity(n_, n_) - wi_ * x * x;
  const Eigen::Map<const Eigen::VectorXd> v(m.data(), n_ * n_);
  return basis_.transpose() * v;
}

double DenseGradientFlow::ForceGradientScale(const Eigen::VectorXd& f) const {
  const Eigen::MatrixXd x = PFromForces(f).inverse();
  const Eigen::MatrixXd linear = wp_ * Eigen::MatrixXd::Identity(n_, n_);
  const Eigen::MatrixXd barrier = wi_ * x * x;
  const Eigen::Map<const Eigen::VectorXd> vl(linear.data(), n_ * n_);
  const Eigen::Map<const Eigen::VectorXd> vb(barrier.data(), n_ * n_);
  return (basis_.transpose() * vl).norm() + (basis_.transpose() * vb).norm();
}

double DenseGradientFlow::Cost(const Eigen::VectorXd& f) const {
  const Eigen::MatrixXd p = PFromForces(f);
  return wp_ * p.trace() + wi_ * p.inverse().trace();
}

}  // namespace grasp::testing
