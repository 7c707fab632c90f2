// Grasps for tests and benchmarks: the paper's section 5 example and random
// grasps on spheres, boxes and cylinders.
#pragma once

#include <random>
#include <vector>

#include "grasp/core/solver_options.h"
#include "grasp/core/types.h"

namespace grasp::testing {

// The paper's four soft fingers on a 50 mm sphere, inputs as printed (4
// decimals), mu = 0.5, mu_t = 0.3.
Grasp PaperGrasp();
Wrench PaperGravity();         // f_e = [0, 0, -5, 0, 0, 0]
Wrench PaperExternalWrench();  // f_e = [-1, -2.5, -6, 0.3, -0.2, 0.5]

enum class Shape { kSphere, kBox, kCylinder };

// k contacts spread over the surface of a shape of size ~radius, with inward
// normals and no tangents given (the core builds the frames).
Grasp SurfaceGrasp(Shape shape, int k, ContactModel model, double radius, std::mt19937* rng);
// k soft fingers evenly spread on a sphere (Fibonacci lattice), like the
// paper's but with any k.
Grasp SphereGrasp(int k, double radius = 50.0);

// The paper's reading of friction (eqs. 1-2) and its fixed weights and steps
// (W_i = 1e-3, delta0 = 0.02, theta = 0.05): today's figures for its cases.
// No margin floor is set.
SolverOptions PaperOptions();

Wrench RandomWrench(double force_scale, double torque_scale, std::mt19937* rng);

// A grasp and the wrench on its object.
struct Case {
  Grasp grasp;
  Wrench wrench;
};
// count cases, k in 3..9, every shape and contact model in turn; unit-size
// objects, loads of a few units.
std::vector<Case> RandomCases(int count, unsigned seed);
// Case i of the benches' soft-and-hard stream: shape i % 3, `contacts`
// soft (i even) or hard (i odd) fingers on a unit-size object, then a
// RandomWrench(2, 0.5), drawn from *rng in that order.
Case SoftAndHardCase(int i, int contacts, std::mt19937* rng);

}  // namespace grasp::testing
