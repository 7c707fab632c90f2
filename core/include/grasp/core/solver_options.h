// Options of a solve, in the style of an Options struct: every field has the
// paper's default, and Validate() names the first field out of range.
#pragma once

#include <optional>
#include <string>
#include <vector>

#include <Eigen/Core>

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
  Eigen::Vector4d force = Eigen::Vector4d::Ones();           // diag of W_p,i
  Eigen::Vector4d barrier = Eigen::Vector4d::Constant(1e-3); // diag of W_i,i
};

struct SolverOptions {
  Method method = Method::kNewton;

  // Safe initial values (section 3).
  double initial_margin = 0.0;  // rho_d in [0, 1)
  double epsilon = 1.1;         // growth factor, > 1
  double delta0 = 0.02;         // initial internal-force step, > 0

  // Optimisation (section 4).
  double step = 0.05;       // theta of eq. (22), gradient flow only, > 0
  int max_iterations = 0;   // 0: 300 for the flow, 100 for Newton
  double force_weight = 1.0;     // W_p = force_weight * I, > 0
  double barrier_weight = 1e-3;  // W_i = barrier_weight * I, > 0
  // Optional per-contact diagonal weights; when non-empty, one per contact,
  // and they replace force_weight / barrier_weight.
  std::vector<ContactWeights> contact_weights;

  // Margin floor rho_min in [0, 1): optimise over cones tightened by
  // 1 / (1 - rho_min) so that every iterate keeps rho_i >= rho_min. Absent:
  // Newton keeps the iterates inside the plain cones (floor 0) and the
  // gradient flow runs unguarded, as in the paper.
  std::optional<double> margin_floor;

  // Newton certificate: decrement^2 / 2 (an estimate of psi - psi*) <=
  // tolerance * max(1, |psi|); then up to two polishing steps.
  double tolerance = 1e-9;

  int ResolvedMaxIterations() const {
    if (max_iterations > 0) return max_iterations;
    return method == Method::kGradientFlow ? 300 : 100;
  }

  // Empty when valid; otherwise a message naming the offending field.
  std::string Validate(int contact_count) const;
};

}  // namespace grasp
