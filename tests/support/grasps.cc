#include "grasps.h"

#include <cmath>

namespace grasp::testing {
namespace {
Contact Soft(const Eigen::Vector3d& r, const Eigen::Vector3d& n, const Eigen::Vector3d& t,
             const Eigen::Vector3d& b) {
  Contact c;
  c.position = r;
  c.normal = n;
  c.tangent = t;
  c.bitangent = b;
  c.model = ContactModel::kSoftFinger;
  c.friction = 0.5;
  c.torsional_friction = 0.3;
  return c;
}
}  // namespace

Grasp PaperGrasp() {
  Grasp g;
  g.contacts = {
      Soft({-35.3553, 0, 35.3553}, {0.7071, 0, -0.7071}, {0.7071, 0, 0.7071}, {0, -1, 0}),
      Soft({0, 50, 0}, {0, -1, 0}, {1, 0, 0}, {0, 0, 1}),
      Soft({-25.0, -43.3013, 0}, {0.5, 0.866, 0}, {-0.866, 0.5, 0}, {0, 0, 1}),
      Soft({30.6186, 17.6777, 35.3553}, {-0.6124, -0.3536, -0.7071}, {0.6124, 0.3536, -0.7071},
           {0.5, -0.866, 0}),
  };
  return g;
}

Wrench PaperGravity() {
  Wrench w;
  w.force = {0, 0, -5};
  return w;
}

Wrench PaperExternalWrench() {
  Wrench w;
  w.force = {-1, -2.5, -6};
  w.torque = {0.3, -0.2, 0.5};
  return w;
}

Grasp SurfaceGrasp(Shape shape, int k, ContactModel model, double radius, std::mt19937* rng) {
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  std::uniform_real_distribution<double> mu(0.3, 1.0);
  Grasp g;
  for (int i = 0; i < k; ++i) {
    Eigen::Vector3d p, n;
    if (shape == Shape::kSphere) {
      Eigen::Vector3d d(u(*rng), u(*rng), u(*rng));
      while (d.norm() < 1e-3) d = {u(*rng), u(*rng), u(*rng)};
      d.normalize();
      p = radius * d;
      n = -d;
    } else if (shape == Shape::kBox) {
      const int face = static_cast<int>((u(*rng) + 1.0) * 3.0) % 6;
      const int axis = face / 2;
      const double sign = face % 2 ? 1.0 : -1.0;
      p = Eigen::Vector3d(u(*rng), u(*rng), u(*rng)) * radius;
      p[axis] = sign * radius;
      n = Eigen::Vector3d::Zero();
      n[axis] = -sign;
    } else {
      const double phi = M_PI * u(*rng);
      p = {radius * std::cos(phi), radius * std::sin(phi), radius * u(*rng)};
      n = {-std::cos(phi), -std::sin(phi), 0.0};
    }
    Contact c;
    c.position = p;
    c.normal = n;
    c.model = model;
    c.friction = mu(*rng);
    c.torsional_friction = 0.5 * mu(*rng);
    g.contacts.push_back(c);
  }
  return g;
}

Grasp SphereGrasp(int k, double radius) {
  Grasp g;
  const double golden = M_PI * (3.0 - std::sqrt(5.0));
  for (int i = 0; i < k; ++i) {
    const double z = 1.0 - (2.0 * i + 1.0) / k;
    const double rr = std::sqrt(1.0 - z * z);
    const Eigen::Vector3d d(rr * std::cos(golden * i), rr * std::sin(golden * i), z);
    Contact c;
    c.position = radius * d;
    c.normal = -d;
    c.model = ContactModel::kSoftFinger;
    c.friction = 0.5;
    c.torsional_friction = 0.3;
    g.contacts.push_back(c);
  }
  return g;
}

Wrench RandomWrench(double force_scale, double torque_scale, std::mt19937* rng) {
  std::normal_distribution<double> n(0.0, 1.0);
  Wrench w;
  w.force = force_scale * Eigen::Vector3d(n(*rng), n(*rng), n(*rng));
  w.torque = torque_scale * Eigen::Vector3d(n(*rng), n(*rng), n(*rng));
  return w;
}

Case SoftAndHardCase(int i, int contacts, std::mt19937* rng) {
  const ContactModel model = i % 2 == 0 ? ContactModel::kSoftFinger : ContactModel::kHardFinger;
  Case c;
  c.grasp = SurfaceGrasp(static_cast<Shape>(i % 3), contacts, model, 1.0, rng);
  c.wrench = RandomWrench(2.0, 0.5, rng);
  return c;
}

SolverOptions PaperOptions() {
  SolverOptions o;
  o.friction_convention = FrictionConvention::kPaper;
  o.barrier_weight = 1e-3;
  o.delta0 = 0.02;
  o.step = 0.05;
  return o;
}

std::vector<Case> RandomCases(int count, unsigned seed) {
  std::mt19937 rng(seed);
  const ContactModel models[] = {ContactModel::kSoftFinger, ContactModel::kHardFinger,
                                 ContactModel::kFrictionless};
  std::vector<Case> cases;
  for (int i = 0; i < count; ++i) {
    const auto shape = static_cast<Shape>(i % 3);
    const int k = 3 + i % 7;
    cases.push_back(
        {SurfaceGrasp(shape, k, models[(i / 3) % 3], 1.0, &rng), RandomWrench(2.0, 0.5, &rng)});
  }
  return cases;
}

}  // namespace grasp::testing
