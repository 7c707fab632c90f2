// Every bad input comes back as INVALID_INPUT naming the contact and field.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>

#include "grasp/core/solver.h"
#include "support/grasps.h"

namespace grasp {
namespace {

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();
constexpr double kInf = std::numeric_limits<double>::infinity();

void ExpectInvalid(const Grasp& g, const Wrench& w, const SolverOptions& o,
                   const std::string& needle) {
  const SolveSummary s = Solve(g, w, o);
  EXPECT_EQ(s.status, Status::kInvalidInput) << needle;
  EXPECT_NE(s.message.find(needle), std::string::npos)
      << "message '" << s.message << "' lacks '" << needle << "'";
}

TEST(BadInput, ContactFieldsAreNamed) {
  const Wrench w = testing::PaperGravity();
  const SolverOptions o;
  struct Case {
    std::function<void(Contact&)> spoil;
    std::string needle;
  };
  const std::vector<Case> cases = {
      {[](Contact& c) { c.position.x() = kNaN; }, "contact 2: position"},
      {[](Contact& c) { c.position.z() = kInf; }, "contact 2: position"},
      {[](Contact& c) { c.position.y() = 1e308; }, "contact 2: position is too large"},
      {[](Contact& c) { c.position.x() = -1e101; }, "overflows the grasp matrix"},
      {[](Contact& c) { c.normal = Eigen::Vector3d::Zero(); }, "contact 2: normal is zero"},
      {[](Contact& c) { c.normal.y() = kNaN; }, "contact 2: normal"},
      {[](Contact& c) { c.friction = 0.0; }, "contact 2: friction"},
      {[](Contact& c) { c.friction = -0.5; }, "contact 2: friction"},
      {[](Contact& c) { c.friction = kNaN; }, "contact 2: friction"},
      {[](Contact& c) { c.torsional_friction = 0.0; }, "contact 2: torsional_friction"},
      {[](Contact& c) { c.tangent = c.normal; }, "contact 2: tangent"},
      {[](Contact& c) { c.bitangent = *c.tangent; }, "contact 2: bitangent"},
      {[](Contact& c) { c.tangent = Eigen::Vector3d(kNaN, 0, 0); }, "contact 2: tangent"},
      {[](Contact& c) { c.max_normal_force = -1.0; }, "contact 2: max_normal_force"},
      {[](Contact& c) { c.model = static_cast<ContactModel>(17); }, "contact 2: model"},
  };
  for (const Case& c : cases) {
    Grasp g = testing::PaperGrasp();
    c.spoil(g.contacts[2]);
    ExpectInvalid(g, w, o, c.needle);
  }
}

// Force limits far too small for the wrench: the verdict and its reason
// agree (no "largest reachable margin" above the one asked for).
TEST(BadInput, TinyForceLimitsGiveAConsistentMessage) {
  Grasp g = testing::PaperGrasp();
  for (Contact& c : g.contacts) c.max_normal_force = 1e-6;
  SolverOptions o = testing::PaperOptions();
  o.initial_margin = 0.2;
  const SolveSummary s = Solve(g, testing::PaperGravity(), o);
  EXPECT_EQ(s.status, Status::kMarginUnreachable);
  EXPECT_NE(s.message.find("max_normal_force"), std::string::npos) << s.message;
  EXPECT_EQ(s.message.find("largest reachable smallest margin"), std::string::npos) << s.message;
}

TEST(BadInput, NoContacts) {
  ExpectInvalid(Grasp(), testing::PaperGravity(), SolverOptions(), "no contacts");
}

TEST(BadInput, WrenchNotFinite) {
  Wrench w = testing::PaperGravity();
  w.torque.y() = kInf;
  ExpectInvalid(testing::PaperGrasp(), w, SolverOptions(), "wrench.torque");
  w = testing::PaperGravity();
  w.force.x() = kNaN;
  ExpectInvalid(testing::PaperGrasp(), w, SolverOptions(), "wrench.force");
}

// Beyond 1e100 a load overflows the solve's norms (at ~1e160 it came back
// MARGIN_UNREACHABLE, a false statement about the grasp); 1e100 itself is
// solved.
TEST(BadInput, WrenchBeyond1e100IsRefusedNamingIt) {
  for (const double scale : {1e101, 1e160, 1e300}) {
    Wrench w = testing::PaperGravity();
    w.force *= scale / w.force.cwiseAbs().maxCoeff();
    ExpectInvalid(testing::PaperGrasp(), w, SolverOptions(), "wrench.force is too large");
    w = testing::PaperGravity();
    w.torque = Eigen::Vector3d(0.0, scale, 0.0);
    ExpectInvalid(testing::PaperGrasp(), w, SolverOptions(), "wrench.torque is too large");
  }
  Wrench w = testing::PaperGravity();
  w.force *= 1e100 / w.force.cwiseAbs().maxCoeff();
  EXPECT_TRUE(Solve(testing::PaperGrasp(), w, SolverOptions()).ok());
}

// Below 1e-100 the load scale's norm underflowed: a 5e-300 load was solved
// in units of 1 and its answer squeezed 1e298 times the load, unwarned.
TEST(BadInput, WrenchBelow1e100thIsRefusedNamingIt) {
  for (const double size : {1e-101, 1e-160, 5e-300}) {
    Wrench w = testing::PaperGravity();
    w.force *= size / w.force.norm();
    ExpectInvalid(testing::PaperGrasp(), w, SolverOptions(), "wrench is too small");
    w.force.setZero();
    w.torque = Eigen::Vector3d(0.0, size, 0.0);
    ExpectInvalid(testing::PaperGrasp(), w, SolverOptions(), "wrench is too small");
  }
  Wrench w = testing::PaperGravity();
  w.force *= 1e-99 / w.force.norm();
  EXPECT_TRUE(Solve(testing::PaperGrasp(), w, SolverOptions()).ok());
  // No load at all is internal forces only.
  EXPECT_TRUE(Solve(testing::PaperGrasp(), Wrench(), SolverOptions()).ok());
}

TEST(BadInput, OptionsOutOfRange) {
  struct Case {
    std::function<void(SolverOptions&)> spoil;
    std::string needle;
  };
  const std::vector<Case> cases = {
      {[](SolverOptions& o) { o.initial_margin = 1.0; }, "options.initial_margin"},
      {[](SolverOptions& o) { o.initial_margin = -0.1; }, "options.initial_margin"},
      {[](SolverOptions& o) { o.epsilon = 1.0; }, "options.epsilon"},
      {[](SolverOptions& o) { o.delta0 = 0.0; }, "options.delta0"},
      {[](SolverOptions& o) { o.step = kNaN; }, "options.step"},
      {[](SolverOptions& o) { o.max_iterations = -1; }, "options.max_iterations"},
      {[](SolverOptions& o) { o.force_weight = 0.0; }, "options.force_weight"},
      {[](SolverOptions& o) { o.barrier_weight = -1.0; }, "options.barrier_weight"},
      {[](SolverOptions& o) { o.margin_floor = 1.0; }, "options.margin_floor"},
      {[](SolverOptions& o) { o.tolerance = 0.0; }, "options.tolerance"},
      {[](SolverOptions& o) { o.contact_weights.resize(2); }, "options.contact_weights"},
      {[](SolverOptions& o) { o.method = static_cast<Method>(9); }, "options.method"},
  };
  for (const Case& c : cases) {
    SolverOptions o = testing::PaperOptions();
    c.spoil(o);
    ExpectInvalid(testing::PaperGrasp(), testing::PaperGravity(), o, c.needle);
  }
}

TEST(BadInput, CostOfInvalidInputIsNaN) {
  EXPECT_TRUE(std::isnan(Cost(Grasp(), Wrench(), ForceMatrix(), SolverOptions())));
}

}  // namespace
}  // namespace grasp
