// The max-margin start: an equilibrium force whose smallest safety margin is
// as large as any equilibrium force can have, found where the paper's
// one-direction iteration cannot reach the desired margin.
//
// Margins are scale-free, so the search is over the homogenised set
// {(h, s) : G h = s (-f_e), s >= 0, sum f3 + s = 1} (s -> 0 covers margins
// reached only as the internal forces grow without bound). For a margin t the
// cones tightened by 1 / (1 - t) admit a force iff the phase-I problem
//   max u  s.t.  P_i(h; t) >= u I  for every contact
// has u* > 0; it is solved by a log-barrier Newton method through the same
// O(k) block elimination as the optimizer. The largest margin is found by
// one barrier path over (h, s, kappa = 1 - margin), with Dinkelbach's
// iteration t <- min_i rho_i(h*(t)) where that path fails.
#pragma once

#include <Eigen/Core>
#include <optional>
#include <string>

#include "grasp/core/grasp_model.h"

namespace grasp::internal {

struct MaxMarginResult {
  bool found = false;          // forces has every margin > target
  bool limit_reached = false;  // stopped at max_steps Newton steps
  // The largest smallest margin the searches reached: a lower bound of the
  // largest reachable one (the search can stop up to ~7e-3 short); when not
  // best_is_exact (a start was found without the full search), the first
  // margin found above the target; the quality where best_is_the_quality.
  double best_margin = 0.0;
  bool best_is_exact = true;
  // Every margin of forces is above this (> target), a quarter of the way
  // from the target to the best.
  double start_margin = 0.0;
  bool best_is_negative = false;  // no force is inside every cone
  // Not found, and a y (dual_certificate.h) proves the target out of reach.
  // best_margin is still the search's best, a lower bound of the largest
  // margin, unless best_is_the_quality.
  bool refusal_proved = false;
  // best_margin is the caller's quality (its proof refused the target):
  // the largest margin to 1e-4.
  bool best_is_the_quality = false;
  Eigen::VectorXd forces;
  int iterations = 0;  // Newton steps in all
  std::string message;
};

// The quality's certificate: no force has every margin above quality + this.
constexpr double kQualityResolution = 1e-4;

// The largest reachable smallest margin (max over equilibrium forces of
// min_i rho_i), certified to within 1e-4: no force has every margin above
// the value + 1e-4. Where no force inside every cone balances the wrench,
// the same over cones widened (negative margins) down to -1, and -1 below.
struct LargestMarginResult {
  double margin = -1.0;
  // When known: an equilibrium force (G f = -f_e) whose smallest margin is
  // `margin`, and a y (dual_certificate.h) proving margin + 1e-4 out of reach.
  Eigen::VectorXd witness;
  std::optional<Vector6d> proof;
  int iterations = 0;
  bool limit_reached = false;
  // margin -1: the phase-I search proved that no force presses at every
  // contact (every force has a margin of -1 or below somewhere).
  bool none_pressing_proved = false;
  // Within 1e-4 for certain: by the proof (at -1 a probe's at -1 + 1e-4),
  // by the bound 1 no margin exceeds, or (at -1, "-1 and below") by the
  // phase-I's proof.
  bool certified() const {
    return proof.has_value() || margin + kQualityResolution >= 1.0 ||
           (margin <= -1.0 && none_pressing_proved);
  }
};
LargestMarginResult FindLargestMargin(const GraspModel& model, const Vector6d& external_wrench,
                                      int max_steps);

// The largest-margin path's dual point, from which FindLargestMargin's first
// probe starts: y on the probes' plane r . y = -1 (r = the balanced rows of
// -external_wrench) and a shift u such that G_i^T y - u e3 lies inside the
// dual cones of `margin` at every contact, up to the path's last step.
struct PathDualPoint {
  Vector6d y = Vector6d::Zero();
  double u = 0.0;
  double margin = 0.0;
};
// That point for a grasp and load, nullopt where the path gives none. For tests.
std::optional<PathDualPoint> LargestMarginPathDualPoint(const GraspModel& model,
                                                        const Vector6d& external_wrench);

// feasibility_only: answer only whether a force above the target exists
// (found), without the searches that say how far one can get.
// The start's forces are the least-force point, along the segment from
// -G^+ f_e to the max-margin force, whose margins reach halfway from the
// target to the largest margin: of the order of the load, not of the
// homogenised search's scale.
// known: the quality, when the caller has already computed it for this
// model and wrench (report_quality). Where its proof covers a target (more
// than 1e-4 above it), the target is refused without a search of its own,
// stating the quality as the best.
MaxMarginResult FindMaxMarginStart(const GraspModel& model, const Vector6d& external_wrench,
                                   double target, int max_steps, bool exact_best = false,
                                   bool feasibility_only = false,
                                   const LargestMarginResult* known = nullptr);

// After an allocation failure the thread's phase-I buffers (kept from one
// search to the next) may hold a freed buffer: Eigen frees the old storage
// before it allocates the new size. Dropping them (leaked, not destroyed)
// lets the thread's next search start with new ones.
void DropThreadPhaseOneBuffers();

}  // namespace grasp::internal
