// Safe initial values of section 3: f(c) = -G^+ f_e + (I - G^+ G) eps^c delta
// with delta_i = [0, 0, delta0, 0] (eqs. 10-14 with the paper's count c, the
// first iteration being c = 1 as in eq. 13 with delta(0) = eps delta0).
//
// The smallest passing c is found in closed form: along the ray
// f_p + s h every detector condition holds on an interval of s, so the
// answer is the first eps^c delta0 inside their intersection, confirmed with
// the literal detector. An empty intersection is the paper iteration's
// failure, known at once instead of by looping to a cap.
#pragma once

#include <Eigen/Core>
#include <optional>
#include <string>

#include "grasp/core/grasp_model.h"

namespace grasp::internal {

// {s >= 0 : a + s h passes the detector at rho_d at every contact} (f3 >= 0,
// rho_i >= rho_d, and, with torsion_check, the paper's |f4| <=
// torsional_friction f3): one interval, since each cone is convex. lo > hi
// when empty.
struct RayInterval {
  double lo = 0.0;
  double hi = 0.0;
  bool empty() const { return lo > hi; }
};
RayInterval PassingInterval(const GraspModel& model, const Eigen::VectorXd& a,
                            const Eigen::VectorXd& h, double rho_d, bool torsion_check = true);

class PaperIteration {
 public:
  PaperIteration() = default;
  PaperIteration(const GraspModel& model, const Vector6d& external_wrench, double epsilon,
                 double delta0);
  // The same as constructing anew, keeping the vectors' storage.
  void Reset(const GraspModel& model, const Vector6d& external_wrench, double epsilon,
             double delta0);

  const Eigen::VectorXd& particular() const { return particular_; }
  const Eigen::VectorXd& direction() const { return direction_; }

  // f(c) of eq. (14).
  Eigen::VectorXd At(int c) const;
  void At(int c, Eigen::VectorXd* f) const;
  // The paper's detector: f3 > 0, rho_i >= rho_d, |f4| <= mu_t f3 everywhere.
  bool Passes(const Eigen::VectorXd& f, double rho_d) const;
  // Smallest c >= 1 where the detector passes, or nullopt when none does.
  // Not const: it evaluates f(c) in a kept buffer.
  std::optional<int> FirstPassing(double rho_d);

 private:
  const GraspModel* model_ = nullptr;
  Eigen::VectorXd particular_;  // -G^+ f_e
  Eigen::VectorXd direction_;   // (I - G^+ G) [0, 0, 1, 0, ...]
  Eigen::VectorXd trial_;       // f(c) while FirstPassing searches
  double epsilon_ = 1.1, delta0_ = 0.0;
};

}  // namespace grasp::internal
