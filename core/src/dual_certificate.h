// Probing a margin from the dual side: either a proof that no equilibrium
// force has every safety margin at or above it, or a force that does.
//
// With K_m the cones tightened to margin m (|D f_t| <= (1 - m) f3) and
// G f = r the equilibrium, a y in R^6 with
//   z_i = G_i^T y in K_m^* for every contact, and r . y < 0
// contradicts any such force: r . y = sum_i z_i . f_i >= 0 (Farkas). The
// dual cone is K_m^* = {z : (1 - m) |D^-1 z_t| <= z3}. Finding y is a
// phase-I problem in six variables (y on the plane r . y = -1, and a shift
// u of every dual cone along its axis), solved by a log-barrier Newton
// method whose systems are 6 x 6 whatever the number of contacts. A proof
// is checked exactly before it is returned, and a force is put back onto
// the equilibrium and its margins measured, so neither can be wrong by
// more than rounding.
#pragma once

#include <Eigen/Core>
#include <vector>

#include "grasp/core/grasp_model.h"

namespace grasp::internal {

// The outcome of one probe at a margin m. The barrier's own point also
// yields a primal force: -grad of the dual-cone barrier lies inside K_m,
// and at a centred point those forces balance a multiple of the load. So a
// probe ends either with a proof (m is out of reach) or with an
// equilibrium force whose every margin is above m, whichever it meets
// first.
struct MarginProbe {
  enum class Outcome { kUnreachable, kReached, kUndecided };
  Outcome outcome = Outcome::kUndecided;
  Vector6d y = Vector6d::Zero();  // kUnreachable: the proof, in the balanced rows
  Eigen::VectorXd forces;         // kReached: G f = rhs, every margin > m
  double reached_margin = 0.0;    // kReached: min_i rho_i of forces
};

// The centred points a probe passed through, one at the start of each
// barrier stage, and its margin. A later probe of the same grasp and load
// at a nearby margin starts from the deepest of them whose stage is still
// coarse against the margins' difference (its barrier gap is wider), instead
// of from the first stage: successive probes of one quality retrace the
// same coarse stages otherwise. A seed (TrailFromDualPoint) holds one point
// at several weights instead.
struct ProbeTrail {
  struct Point {
    Eigen::Matrix<double, 5, 1> v;
    double weight = 0.0;
  };
  double margin = 0.0;
  std::vector<Point> points;
  // points[0] is a cold start (a first stage from v = 0), as in the trail of
  // a probe that started cold; false for a seed and the trails it leads to.
  bool starts_cold = false;
  bool started_deeper = false;  // the last probe did not start cold
};

// A trail for a first probe, from a dual point known elsewhere (the
// largest-margin path's multipliers): y on the plane r . y = -1 (projected
// onto it) and a shift u such that G_i^T y - u e3 lies inside the dual cones
// of `margin` at every contact.
// Its points are y at barrier weights from the one that puts u as far below
// the smallest slack as the barrier's gap, down by 10x four times (the probe
// starts from the deepest its margin's difference allows). Empty where u is
// not below every slack.
ProbeTrail TrailFromDualPoint(const GraspModel& model, const Vector6d& rhs, double margin,
                              const Vector6d& y, double u);

// Undecided where neither was found: with no normal-force limits, that is
// where a subset of the contacts can squeeze the object among themselves
// above the margin (every proof then sits on the dual cones' boundary, out
// of the barrier's reach). Contacts with a normal-force limit are not
// handled (undecided). *steps counts Newton steps whatever the outcome.
// trail (optional): read for the start, then replaced by this probe's own.
MarginProbe ProbeMargin(const GraspModel& model, const Vector6d& rhs, double margin, int* steps,
                        ProbeTrail* trail = nullptr);

// ProbeMargin from `trail`, and once more from its first stage where a
// deeper start ended undecided (retry_cold false: the caller already has
// that cold probe's answer).
MarginProbe ProbeMarginFromTrail(const GraspModel& model, const Vector6d& rhs, double margin,
                                 int* steps, ProbeTrail* trail, bool retry_cold = true);

// The lowest margin y proves out of reach (>= every contact's
// 1 - z3 / |D^-1 z_t|); 1 or more when y proves nothing.
double ProvedMargin(const GraspModel& model, const Vector6d& rhs, const Vector6d& y);

// The exact check of such a proof (closed dual cones, r . y < 0, with a
// relative allowance for the rounding of G^T y).
bool CertifiesUnreachable(const GraspModel& model, const Vector6d& rhs, double margin,
                          const Vector6d& y);

}  // namespace grasp::internal
