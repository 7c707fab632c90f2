// Options of a solve, in the style of an Options struct: every field has the
// paper's default, and Validate() names the first field out of range.
#pragma once

#include <Eigen/Core>
#include <optional>
#include <string>
#include <vector>

#include "grasp/core/types.h"

namespace grasp {

enum class Method {
  kNewton,        // exact minimiser by feasible damped Newton (default)
  kGradientFlow,  // eq. (22) read literally
  kInitialOnly,   // stop at the safe initial values (section 3)
};

const char* MethodName(Method method);

// Per-contact diagonal weights, entries in [tangent, bitangent, normal,
// torsion] row order of the friction matrix P_i of eq. (2). Only the entries
// a contact model has are used.
struct ContactWeights {
  Eigen::Vector4d force = Eigen::Vector4d::Ones();            // diag of W_p,i
  Eigen::Vector4d barrier = Eigen::Vector4d::Constant(1e-3);  // diag of W_i,i
};

// The default margin floor of a Newton solve that sets neither margin_floor
// nor initial_margin (lowered to half the largest margin found, or of the
// quality with report_quality, with a warning, where the grasp does not
// reach it).
constexpr double kDefaultMarginFloor = 0.1;
// Default barrier weight per squared unit of the load scale F (see
// SolverOptions): W_i = 4e-5 F^2 I, i.e. the paper's 1e-3 for its 5 N load.
constexpr double kDefaultRelativeBarrierWeight = 4e-5;
// Default delta0 and flow step per unit of F: delta0 = 0.004 F, theta =
// 0.01 F (0.02 and 0.05 for a 5 N load, the paper's values).
constexpr double kDefaultRelativeDelta0 = 0.004;
constexpr double kDefaultRelativeStep = 0.01;

// The load scale F of a request: max(|f_e force|, |f_e torque about c| / L),
// c the contacts' centroid and L their RMS distance from it (so F does not
// depend on where the caller puts the origin); |f_e force| alone where the
// contacts coincide; 1 for a zero wrench.
// Defaults that carry a force unit are multiples of F, so that a request's
// answer does not depend on the caller's units.
struct SolverOptions {
  Method method = Method::kNewton;
  FrictionConvention friction_convention = FrictionConvention::kCoulomb;

  // Safe initial values (section 3).
  // rho_d in [0, 1); absent: 0 for the iteration, and no floor implied.
  std::optional<double> initial_margin;
  double epsilon = 1.1;          // growth factor, > 1
  std::optional<double> delta0;  // > 0, a force; absent: 0.004 F
  // Cap on the initial phase: eq. (13)'s count, or the max-margin start's
  // Newton steps; 0 means 10000. Beyond it the solve ends with
  // Status::kInitialLimit.
  int max_initial_iterations = 0;

  // Optimisation (section 4).
  // theta of eq. (22), gradient flow only, > 0: a force (the step's largest
  // entry); absent: 0.01 F.
  std::optional<double> step;
  int max_iterations = 0;     // 0: 300 for the flow, 100 for Newton
  double force_weight = 1.0;  // W_p = force_weight * I, > 0
  // W_i = barrier_weight * I, > 0, in force^2; absent: 4e-5 F^2.
  std::optional<double> barrier_weight;
  // Optional per-contact diagonal weights; when non-empty, one per contact,
  // and they replace force_weight / barrier_weight.
  std::vector<ContactWeights> contact_weights;

  // Margin floor rho_min in [0, 1): optimise over cones tightened by
  // 1 / (1 - rho_min) so that every iterate keeps rho_i >= rho_min. Absent:
  // Newton uses rho_d when initial_margin is set, else kDefaultMarginFloor
  // (lowered where unreachable); the gradient flow runs unguarded, as in the
  // paper. 0: the plain optimum of psi.
  std::optional<double> margin_floor;

  // Newton certificate: decrement^2 / 2 (an estimate of psi - psi*) <=
  // tolerance * max(1, |psi|); then up to two polishing steps.
  double tolerance = 1e-9;

  // Also compute SolveSummary::max_margin, the grasp's quality for this
  // wrench (up to a second solve's cost).
  bool report_quality = false;

  int ResolvedMaxIterations() const {
    if (max_iterations > 0) return max_iterations;
    return method == Method::kGradientFlow ? 300 : 100;
  }
  int ResolvedMaxInitialIterations() const {
    return max_initial_iterations > 0 ? max_initial_iterations : 10000;
  }

  // Empty when valid; otherwise a message naming the offending field.
  std::string Validate(int contact_count) const;
};

}  // namespace grasp
