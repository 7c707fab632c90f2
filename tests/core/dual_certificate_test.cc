// The quality's two sides, each checked by an independent computation: a
// force that reaches it (equilibrium and margins recomputed here from the
// public SafetyMargin), and a y that proves 1e-4 above it out of reach
// (checked against forces sampled inside the tightened cones, not by the
// dual-cone formula the proof was found with).
#include "dual_certificate.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <functional>
#include <numbers>
#include <random>

#include "grasp/core/grasp_model.h"
#include "grasp/core/solver.h"
#include "max_margin.h"
#include "support/grasps.h"

namespace grasp {
namespace {

using testing::Case;

Vector6d Rhs(const Wrench& w) {
  Vector6d f;
  f << w.force, w.torque;
  return -f;
}

double SmallestMargin(const GraspModel& m, const Eigen::VectorXd& forces) {
  double smallest = 1.0;
  for (int i = 0; i < m.contact_count(); ++i) {
    const ContactFrame& f = m.frame(i);
    smallest = std::min(smallest, SafetyMargin(f.model, m.convention(), f.friction,
                                               f.torsional_friction, forces.segment<4>(4 * i)));
  }
  return smallest;
}

// A force inside contact i's cone tightened to `margin`, drawn at random
// (on its boundary half of the time: the proof must hold there too).
Eigen::Vector4d SampleInCone(const ContactFrame& f, FrictionConvention convention, double margin,
                             std::mt19937* rng) {
  std::normal_distribution<double> normal;
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  Eigen::Vector4d x = Eigen::Vector4d::Zero();
  x[2] = 1.0;
  if (f.model == ContactModel::kFrictionless) return x;
  for (int j : {0, 1, 3}) {
    if (f.active[j]) x[j] = normal(*rng);
  }
  // Scale the tangential part until the margin is exactly `margin`, then
  // maybe pull it inside: rho = 1 - |D x_t| / x3 is linear in the scale.
  const double at_one =
      1.0 - SafetyMargin(f.model, convention, f.friction, f.torsional_friction, x);
  if (at_one > 0.0) {
    const double scale = (1.0 - margin) / at_one * (unit(*rng) < 0.5 ? 1.0 : unit(*rng));
    for (int j : {0, 1, 3}) x[j] *= scale;
  }
  return x;
}

// y proves `margin` out of reach, checked without the dual-cone formula:
// sum_i z_i . f_i = y . (G f) for any forces; for forces inside the cones
// tightened to `margin` every term must be >= 0, while an equilibrium force
// would make the sum y . rhs < 0.
void ExpectProofOfUnreachable(const GraspModel& m, const Vector6d& rhs, const Vector6d& y,
                              double margin, std::mt19937* rng) {
  EXPECT_LT(y.dot(m.ScaleRows(rhs)), 0.0);
  for (int i = 0; i < m.contact_count(); ++i) {
    const Eigen::Vector4d z = m.scaled_matrix().middleCols<4>(4 * i).transpose() * y;
    for (int sample = 0; sample < 200; ++sample) {
      const Eigen::Vector4d f = SampleInCone(m.frame(i), m.convention(), margin, rng);
      ASSERT_GE(z.dot(f), -1e-12 * z.norm() * f.norm()) << "contact " << i;
    }
  }
}

TEST(MarginProbe, NeverProvesAReachedMarginUnreachable) {
  int checked = 0;
  for (const Case& c : testing::RandomCases(120, 5)) {
    GraspModel m;
    std::string error;
    if (!GraspModel::Build(c.grasp, FrictionConvention::kCoulomb, &m, &error) || m.rank() < 6) {
      continue;
    }
    // A start the phase-I search found at a margin: the probe just below
    // its smallest margin must not call it out of reach.
    SolverOptions o;
    o.method = Method::kInitialOnly;
    o.initial_margin = 0.05;
    const SolveSummary s = Solve(c.grasp, c.wrench, o);
    if (s.status != Status::kOptimal) continue;
    const double reached = s.initial.margins.minCoeff();
    int steps = 0;
    for (double below : {1e-3, 1e-6}) {
      const internal::MarginProbe probe =
          internal::ProbeMargin(m, Rhs(c.wrench), reached - below, &steps);
      EXPECT_NE(probe.outcome, internal::MarginProbe::Outcome::kUnreachable)
          << "k " << m.contact_count() << " reached " << reached;
    }
    ++checked;
  }
  EXPECT_GE(checked, 40);
}

// Probes at a search's sequence of margins around a quality (below it, then
// above it, then between), each from its first stage and from trail():
// wherever both decide, the same outcome, and the right one (above the
// quality's proof no force exists; below its witness a proof cannot).
struct ProbePairs {
  int compared = 0, started_deeper = 0, warm_steps = 0, cold_steps = 0;
};
void ProbeBothWays(const GraspModel& m, const Vector6d& rhs, double quality,
                   const std::function<internal::ProbeTrail*()>& trail, ProbePairs* pairs) {
  using Outcome = internal::MarginProbe::Outcome;
  for (double offset : {-3e-3, 4e-4, -2e-4, 1.5e-4}) {
    const double margin = quality + offset;
    int cold = 0, warm = 0;
    const internal::MarginProbe a = internal::ProbeMargin(m, rhs, margin, &cold);
    internal::ProbeTrail* t = trail();
    const internal::MarginProbe b = internal::ProbeMargin(m, rhs, margin, &warm, t);
    pairs->started_deeper += t->started_deeper ? 1 : 0;
    pairs->cold_steps += cold, pairs->warm_steps += warm;
    if (a.outcome == Outcome::kUndecided || b.outcome == Outcome::kUndecided) continue;
    ++pairs->compared;
    EXPECT_EQ(a.outcome, b.outcome) << "margin " << margin << " quality " << quality;
    EXPECT_EQ(b.outcome, offset > 0.0 ? Outcome::kUnreachable : Outcome::kReached);
    if (b.outcome == Outcome::kReached) EXPECT_GT(SmallestMargin(m, b.forces), margin);
  }
}

// Calls fn(model, rhs, quality) for each case whose quality has a proof and
// lies inside (-0.9, 0.9).
void ForEachProvedQuality(const std::vector<Case>& cases,
                          const std::function<void(const GraspModel&, const Vector6d&,
                                                   const internal::LargestMarginResult&)>& fn) {
  for (const Case& c : cases) {
    GraspModel m;
    std::string error;
    if (!GraspModel::Build(c.grasp, FrictionConvention::kCoulomb, &m, &error) || m.rank() < 6) {
      continue;
    }
    const Vector6d rhs = Rhs(c.wrench);
    const internal::LargestMarginResult q = internal::FindLargestMargin(m, -rhs, 10000);
    if (!q.proof || q.margin <= -0.9 || q.margin >= 0.9) continue;
    fn(m, rhs, q);
  }
}

// A probe that starts from the last probe's trail (dual_certificate.h)
// answers as the same probe from its first stage does, wherever both decide,
// and the probes of a quality's search take fewer steps from their trails.
TEST(MarginProbe, AProbeFromATrailDecidesAsAColdOne) {
  ProbePairs pairs;
  ForEachProvedQuality(testing::RandomCases(150, 23), [&](const GraspModel& m, const Vector6d& rhs,
                                                          const internal::LargestMarginResult& q) {
    internal::ProbeTrail trail;
    ProbeBothWays(
        m, rhs, q.margin, [&] { return &trail; }, &pairs);
  });
  // (196 compared, 72 started deeper, 2 478 steps against 3 673 when written.)
  EXPECT_GE(pairs.compared, 150);
  EXPECT_GE(pairs.started_deeper, pairs.compared / 4);
  EXPECT_LT(pairs.warm_steps, pairs.cold_steps);
}

// A probe that starts from a dual point known elsewhere (the quality's own
// proof here, as the largest-margin path hands its multipliers to the first
// probe) answers as the same probe from its first stage does, wherever both
// decide; a point whose shift is not below the slacks gives no trail.
TEST(MarginProbe, AProbeFromADualPointDecidesAsAColdOne) {
  ProbePairs pairs;
  ForEachProvedQuality(testing::RandomCases(150, 29), [&](const GraspModel& m, const Vector6d& rhs,
                                                          const internal::LargestMarginResult& q) {
    const double at = q.margin + internal::kQualityResolution;  // the proof's margin
    EXPECT_TRUE(internal::TrailFromDualPoint(m, rhs, at, *q.proof, 1e6).points.empty());
    const internal::ProbeTrail seed = internal::TrailFromDualPoint(m, rhs, at, *q.proof, 0.0);
    EXPECT_EQ(seed.points.size(), 5u);
    internal::ProbeTrail trail;  // the seed anew for each probe
    ProbeBothWays(
        m, rhs, q.margin, [&] { return &(trail = seed); }, &pairs);
    // A probe that took a seed's point leaves a trail that does not start
    // cold (a later probe from it is a deeper start, retried cold).
    EXPECT_EQ(trail.starts_cold, !trail.started_deeper);
  });
  // (220 compared, 219 started past their first stage, when written.)
  EXPECT_GE(pairs.compared, 150);
  EXPECT_GE(pairs.started_deeper, pairs.compared / 2);
}

// The largest-margin path's dual point lies on the probes' plane and, for
// nearly every grasp, inside the dual cones of its margin (where the path's
// last step is not yet negligible it may not: that point gives no trail).
TEST(MarginProbe, ThePathsDualPointIsOnThePlaneAndInsideTheCones) {
  int points = 0, inside = 0;
  for (const Case& c : testing::RandomCases(300, 31)) {
    GraspModel m;
    std::string error;
    if (!GraspModel::Build(c.grasp, FrictionConvention::kCoulomb, &m, &error) || m.rank() < 6) {
      continue;
    }
    const Vector6d rhs = Rhs(c.wrench);
    const std::optional<internal::PathDualPoint> d = internal::LargestMarginPathDualPoint(m, -rhs);
    if (!d) continue;
    ++points;
    const Vector6d r = m.ScaleRows(rhs);
    EXPECT_NEAR(r.dot(d->y), -1.0, 1e-12 * (1.0 + r.norm() * d->y.norm()));
    const internal::ProbeTrail seed = internal::TrailFromDualPoint(m, rhs, d->margin, d->y, d->u);
    if (seed.points.empty()) continue;
    ++inside;
    // Inside: every contact's G_i^T y - u e3 is strictly in the dual cone.
    const auto& g = m.scaled_matrix();
    for (int i = 0; i < m.contact_count(); ++i) {
      Eigen::Vector4d z = g.middleCols<4>(4 * i).transpose() * d->y;
      z[2] -= d->u;
      const ContactFrame& f = m.frame(i);
      if (f.model == ContactModel::kFrictionless) {
        EXPECT_GT(z[2], 0.0);
        continue;
      }
      const double kappa = 1.0 - d->margin;
      double tangential = f.active[0] ? (z[0] * z[0] + z[1] * z[1]) / (f.alpha * f.alpha) : 0.0;
      if (f.active[3]) tangential += z[3] * z[3] / (f.beta * f.beta);
      EXPECT_GT(z[2], kappa * std::sqrt(tangential)) << "contact " << i;
    }
  }
  // (173 points, all inside, when written.)
  EXPECT_GE(points, 150);
  EXPECT_GE(inside, points * 9 / 10) << inside << " of " << points;
}

// A probe that returns before its first stage (a margin outside (-1, 1))
// leaves an empty trail of its own, not the last probe's.
TEST(MarginProbe, AProbeThatCannotStartLeavesAnEmptyTrail) {
  const Case c = testing::RandomCases(40, 23)[3];
  GraspModel m;
  std::string error;
  ASSERT_TRUE(GraspModel::Build(c.grasp, FrictionConvention::kCoulomb, &m, &error)) << error;
  const Vector6d rhs = Rhs(c.wrench);
  const internal::LargestMarginResult q = internal::FindLargestMargin(m, -rhs, 10000);
  internal::ProbeTrail trail;
  int steps = 0;
  internal::ProbeMargin(m, rhs, q.margin - 1e-3, &steps, &trail);
  internal::ProbeMargin(m, rhs, q.margin - 5e-4, &steps, &trail);
  ASSERT_FALSE(trail.points.empty());
  const internal::MarginProbe out = internal::ProbeMargin(m, rhs, 1.0, &steps, &trail);
  EXPECT_EQ(out.outcome, internal::MarginProbe::Outcome::kUndecided);
  EXPECT_TRUE(trail.points.empty());
  EXPECT_FALSE(trail.started_deeper);
  EXPECT_EQ(trail.margin, 1.0);
}

// `contacts` fingers on the side of a 25 mm cylinder (heights within 30 mm
// of its middle), every normal horizontal and inward; soft fingers with
// gamma = 1 mm or hard ones, mu = 0.5.
Grasp SideGrasp(int contacts, ContactModel model, std::mt19937* rng) {
  std::uniform_real_distribution<double> angle(0.0, 2.0 * std::numbers::pi), height(-30.0, 30.0);
  Grasp grasp;
  for (int i = 0; i < contacts; ++i) {
    const double a = angle(*rng);
    Contact c;
    c.position = Eigen::Vector3d(25.0 * std::cos(a), 25.0 * std::sin(a), height(*rng));
    c.normal = Eigen::Vector3d(-std::cos(a), -std::sin(a), 0.0);
    c.model = model;
    c.friction = 0.5;
    c.torsional_friction = model == ContactModel::kSoftFinger ? 1.0 : 0.0;
    grasp.contacts.push_back(c);
  }
  return grasp;
}

// A cylinder held from its side under its weight: every normal is
// horizontal and the load vertical, so at a probe's cold start (y along
// the load) every contact's dual axis z3 is 0, and for a load tilted by
// eps a fraction ~eps of the rest. Cold probes decide there as elsewhere:
// a proof above the quality, a force below it. (Where the start's scale
// was the mean |z3|, none decided at eps = 0; where it switched to the mean
// |z| only below 1e-9 of it, none from eps = 1e-8.)
TEST(MarginProbe, ColdProbesDecideWhereNoNormalHasAComponentAlongTheLoad) {
  for (const double eps : {0.0, 1e-8, 1e-6, 1e-3}) {
    std::mt19937 rng(3);
    const Wrench weight{Eigen::Vector3d(5.0 * eps, 0.0, -5.0), Eigen::Vector3d::Zero()};
    int decided = 0, qualities = 0;
    for (int g = 0; g < 20; ++g) {
      const Grasp grasp = SideGrasp(3 + g % 4, ContactModel::kSoftFinger, &rng);
      GraspModel m;
      std::string error;
      ASSERT_TRUE(GraspModel::Build(grasp, FrictionConvention::kCoulomb, &m, &error)) << error;
      const Vector6d rhs = Rhs(weight);
      const internal::LargestMarginResult q = internal::FindLargestMargin(m, -rhs, 10000);
      if (!(q.margin > -0.99 && q.margin < 0.99)) continue;
      ++qualities;
      int steps = 0;
      const internal::MarginProbe above = internal::ProbeMargin(m, rhs, q.margin + 1e-3, &steps);
      const internal::MarginProbe below = internal::ProbeMargin(m, rhs, q.margin - 1e-3, &steps);
      EXPECT_NE(above.outcome, internal::MarginProbe::Outcome::kReached) << "grasp " << g;
      EXPECT_NE(below.outcome, internal::MarginProbe::Outcome::kUnreachable) << "grasp " << g;
      if (above.outcome == internal::MarginProbe::Outcome::kUnreachable) {
        EXPECT_TRUE(internal::CertifiesUnreachable(m, rhs, q.margin + 1e-3, above.y));
        ++decided;
      }
      if (below.outcome == internal::MarginProbe::Outcome::kReached) {
        EXPECT_GT(SmallestMargin(m, below.forces), q.margin - 1e-3);
        ++decided;
      }
    }
    std::printf("load tilted %g: %d qualities, %d of their probes decided\n", eps, qualities,
                decided);
    // (12 qualities in (-0.99, 0.99) at each tilt, 24 of their 24 probes
    // decided, when written.)
    EXPECT_GE(qualities, 10) << "tilt " << eps;
    EXPECT_GE(decided, 2 * qualities * 9 / 10)
        << decided << " of " << 2 * qualities << ", tilt " << eps;
  }
}

TEST(LargestMargin, EveryQualityIsWitnessedByAForceAndMostByAProof) {
  std::mt19937 rng(11);
  int witnessed = 0, proved = 0, compared = 0;
  // Each case in both conventions: the paper's (alpha = sqrt(1/mu)) and
  // Coulomb's (1/mu) weigh the cones differently.
  const std::vector<Case> cases = testing::RandomCases(150, 71);
  for (int pass = 0; pass < 300; ++pass) {
    const Case& c = cases[pass % 150];
    const FrictionConvention convention =
        pass < 150 ? FrictionConvention::kCoulomb : FrictionConvention::kPaper;
    GraspModel m;
    std::string error;
    if (!GraspModel::Build(c.grasp, convention, &m, &error) || m.rank() < 6) continue;
    const Vector6d rhs = Rhs(c.wrench);
    Vector6d fe = -rhs;
    const internal::LargestMarginResult r = internal::FindLargestMargin(m, fe, 10000);
    if (r.margin <= -1.0 || r.margin + 1e-4 >= 1.0) continue;
    ++compared;
    if (r.witness.size() == m.size()) {
      ++witnessed;
      const Vector6d residual = m.Apply(r.witness) - rhs;
      EXPECT_LE(residual.norm(), 1e-8 * (1.0 + rhs.norm()));
      EXPECT_NEAR(SmallestMargin(m, r.witness), r.margin, 1e-9);
    }
    if (!r.proof) continue;
    ++proved;
    ExpectProofOfUnreachable(m, rhs, *r.proof, r.margin + 1e-4, &rng);
  }
  EXPECT_GE(compared, 120);
  // Every quality here comes from the path or a probe, both with a force.
  EXPECT_GE(witnessed, compared * 9 / 10);
  EXPECT_GE(proved, compared / 2);
  std::printf("%d qualities: %d witnessed, %d proved by a y\n", compared, witnessed, proved);
}

// A quality of -1 ("-1 and below") is certified by the phase-I's proof that
// no force presses at every contact, or else by a probe's proof that no
// force has every margin above -1 + 1e-4, checked here by sampling.
TEST(LargestMargin, MinusOneIsCertifiedByAProbeWhereThePhaseOneProvesNothing) {
  std::mt19937 rng(5);
  int at_minus_one = 0, by_phase_one = 0, by_probe = 0;
  for (const Case& c : testing::RandomCases(3000, 7)) {
    GraspModel m;
    std::string error;
    if (!GraspModel::Build(c.grasp, FrictionConvention::kCoulomb, &m, &error) || m.rank() < 6) {
      continue;
    }
    const Vector6d rhs = Rhs(c.wrench);
    const internal::LargestMarginResult r = internal::FindLargestMargin(m, -rhs, 10000);
    if (r.margin > -1.0) continue;
    ++at_minus_one;
    if (r.none_pressing_proved) {
      ++by_phase_one;
      continue;
    }
    if (!r.proof) continue;
    ++by_probe;
    EXPECT_TRUE(r.certified());
    ExpectProofOfUnreachable(m, rhs, *r.proof, -1.0 + internal::kQualityResolution, &rng);
  }
  std::printf("%d at -1: %d proved by the phase I, %d by a probe, %d not certified\n", at_minus_one,
              by_phase_one, by_probe, at_minus_one - by_phase_one - by_probe);
  // (243 at -1: 195 proved by the phase I, 28 by a probe, 20 not certified
  // when written; none by a probe before.)
  EXPECT_GE(by_probe, 10);
}

// The proof a quality keeps covers the quality + 1e-4, however the probes
// got there: galloping, bisecting, a far cold probe after undecided ones,
// or a probe at -1 + 1e-4. (Before 3cadddd a far probe's proof could
// replace a tighter one: found by reading the code, not seen on these
// grasps.) Random grasps and side grasps with tilted loads.
TEST(LargestMargin, TheProofKeptCoversTheQualityPlusItsResolution) {
  std::vector<Case> cases = testing::RandomCases(1500, 41);
  std::mt19937 rng(9);
  for (int g = 0; g < 200; ++g) {
    Case c;
    c.grasp = SideGrasp(3 + g % 4,
                        g % 2 == 0 ? ContactModel::kSoftFinger : ContactModel::kHardFinger, &rng);
    c.wrench =
        Wrench{Eigen::Vector3d(5.0 * std::pow(10.0, -(g % 9)), 0.0, -5.0), Eigen::Vector3d::Zero()};
    cases.push_back(c);
  }
  int proofs = 0;
  for (const Case& c : cases) {
    GraspModel m;
    std::string error;
    if (!GraspModel::Build(c.grasp, FrictionConvention::kCoulomb, &m, &error)) continue;
    const Vector6d rhs = Rhs(c.wrench);
    const internal::LargestMarginResult r = internal::FindLargestMargin(m, -rhs, 10000);
    if (!r.proof || !(r.margin + internal::kQualityResolution < 1.0)) continue;
    ++proofs;
    EXPECT_TRUE(
        internal::CertifiesUnreachable(m, rhs, r.margin + internal::kQualityResolution, *r.proof))
        << "quality " << r.margin;
  }
  std::printf("%d proofs checked\n", proofs);
  // (977 proofs when written.)
  EXPECT_GE(proofs, 900);
}

TEST(MaxMarginStart, RefusesOnlyWithAProofAndStartsBelowTheLargestMargin) {
  int refused = 0, proved = 0, started = 0;
  for (const Case& c : testing::RandomCases(90, 13)) {
    GraspModel m;
    std::string error;
    if (!GraspModel::Build(c.grasp, FrictionConvention::kCoulomb, &m, &error) || m.rank() < 6) {
      continue;
    }
    Vector6d fe = -Rhs(c.wrench);
    const internal::LargestMarginResult best = internal::FindLargestMargin(m, fe, 10000);
    if (!(best.margin > 0.02 && best.margin < 0.98)) continue;
    const internal::MaxMarginResult above =
        internal::FindMaxMarginStart(m, fe, best.margin + 0.01, 10000);
    EXPECT_FALSE(above.found);
    ++refused;
    if (above.refusal_proved) ++proved;
    const internal::MaxMarginResult below =
        internal::FindMaxMarginStart(m, fe, best.margin - 0.01, 10000);
    EXPECT_TRUE(below.found) << below.message << " k " << m.contact_count();
    if (below.found) {
      ++started;
      EXPECT_GT(SmallestMargin(m, below.forces), best.margin - 0.01);
    }
  }
  EXPECT_GE(refused, 30);
  EXPECT_GE(proved, refused * 9 / 10);
  std::printf("%d refusals, %d proved; %d starts\n", refused, proved, started);
}

// Random grasps (rank 6, Coulomb) under their load as given, reversed, and
// with a torque 20 times its own: many grasps hold the first, fewer the
// others.
struct Loaded {
  GraspModel model;
  Vector6d fe;
};
std::vector<Loaded> UnderThreeLoads(int count, unsigned seed) {
  std::vector<Loaded> out;
  for (const Case& c : testing::RandomCases(count, seed)) {
    GraspModel m;
    std::string error;
    if (!GraspModel::Build(c.grasp, FrictionConvention::kCoulomb, &m, &error) || m.rank() < 6) {
      continue;
    }
    Vector6d loads[3] = {-Rhs(c.wrench), Rhs(c.wrench), -Rhs(c.wrench)};
    loads[2].tail<3>() *= 20.0;
    for (const Vector6d& fe : loads) out.push_back({m, fe});
  }
  return out;
}

// "No force lies inside every cone" agrees with the quality: said wherever
// the quality is below 0 (mostly with a proof), never where it is above.
TEST(MaxMarginStart, SaysNothingIsInsideTheConesExactlyWhereTheQualityIsNegative) {
  int negative = 0, proved = 0, positive = 0;
  for (const auto& [m, fe] : UnderThreeLoads(120, 29)) {
    const double quality = internal::FindLargestMargin(m, fe, 10000).margin;
    if (std::abs(quality) < 1e-3) continue;
    const internal::MaxMarginResult r = internal::FindMaxMarginStart(m, fe, 0.1, 10000);
    if (quality < 0.0) {
      ++negative;
      EXPECT_FALSE(r.found);
      EXPECT_TRUE(r.best_is_negative) << "quality " << quality;
      if (r.best_is_negative && r.refusal_proved) ++proved;
    } else {
      ++positive;
      EXPECT_FALSE(r.best_is_negative) << "quality " << quality;
    }
  }
  EXPECT_GE(negative, 30);
  EXPECT_GE(proved, negative * 3 / 4);  // the rest by the path and a climb from 0
  EXPECT_GE(positive, 30);
  std::printf("%d loads out of every cone (%d proved), %d inside\n", negative, proved, positive);
}

// The quality's other side: a force whose margins all reach the quality
// (less 1e-3) exists, found by the start's own search, also where the
// probes were undecided and the primal fallback ended the search.
TEST(LargestMargin, SomeForceReachesEveryQuality) {
  int checked = 0;
  for (const auto& [m, fe] : UnderThreeLoads(200, 37)) {
    const double quality = internal::FindLargestMargin(m, fe, 10000).margin;
    if (!(quality > -0.99 && quality < 0.99)) continue;
    ++checked;
    const internal::MaxMarginResult start =
        internal::FindMaxMarginStart(m, fe, quality - 1e-3, 10000);
    EXPECT_TRUE(start.found) << "quality " << quality << " k " << m.contact_count();
  }
  EXPECT_GE(checked, 200);
}

// The probes' barrier Hessian is positive definite in exact arithmetic but
// not always to working precision (pivots 1e-16..1e-19 of the largest): the
// unpivoted factorisation refuses it there, and the probe must go on with a
// pivoting one. These random grasps' qualities were certified before the
// unpivoted factorisation and lost their proofs without the fallback.
TEST(LargestMargin, ProbesGoOnWhereTheirHessianIsSingularToWorkingPrecision) {
  const std::vector<std::pair<unsigned, std::vector<int>>> lost = {
      {11u, {322, 1094, 1753, 2284, 2419, 3589, 3913}}, {12u, {140, 2507, 2958, 3400, 4885}}};
  for (const auto& [seed, indices] : lost) {
    std::mt19937 rng(seed);
    for (int i = 0, next = 0; next < static_cast<int>(indices.size()); ++i) {
      const auto [g, w] = testing::SoftAndHardCase(i, 3 + i % 9, &rng);
      if (i != indices[next]) continue;
      ++next;
      SolverOptions o;
      o.report_quality = true;
      const SolveSummary s = Solve(g, w, o);
      ASSERT_TRUE(s.max_margin.has_value()) << "seed " << seed << " grasp " << i;
      EXPECT_TRUE(s.max_margin_certified)
          << "seed " << seed << " grasp " << i << ": quality " << *s.max_margin;
    }
  }
}

}  // namespace
}  // namespace grasp
